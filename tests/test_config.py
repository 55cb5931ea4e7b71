import pytest

from mincd_bench.config import load_config
from mincd_bench.errors import InputError


def test_profiles_inherit_paper_values():
    paper, cpu, smoke = load_config("paper"), load_config("cpu"), load_config("smoke")
    assert paper.data.image_size == [480, 640] and paper.data.max_points == 30000
    assert (
        paper.train.lr == 1e-4
        and paper.train.epochs == 20
        and paper.eval.ransac_iterations == 50000
    )
    assert cpu.train.lr == paper.train.lr  # only sizes and schedule change
    assert smoke.data.image_size != cpu.data.image_size
    assert smoke.model.point.kernel_size == paper.model.point.kernel_size


def test_overrides_and_digest():
    from mincd_bench.bench.reporting.records import config_digest

    a = load_config("smoke", ["train.epochs=3", "data.augment.jitter=0.001"])
    assert a.train.epochs == 3 and a.data.augment.jitter == 0.001
    assert config_digest(a) != config_digest(load_config("smoke"))
    assert config_digest(load_config("smoke")) == config_digest(load_config("smoke"))


@pytest.mark.parametrize("bad", ["train.epoch=3", "nosuch.key=1", "train.epochs"])
def test_bad_override_is_an_input_error(bad):
    with pytest.raises(InputError):
        load_config("smoke", [bad])


def test_unknown_profile():
    with pytest.raises(InputError, match="expected one of"):
        load_config("laptop")


@pytest.mark.parametrize(
    "override, message",
    [
        ("eval.ransac_iterations=abc", 'expected an integer (the profile has 500), found "abc"'),
        ("eval.ransac_iterations=1.5", "expected an integer (the profile has 500), found 1.5"),
        ("eval.ransac_iterations=null", "expected an integer (the profile has 500), found null"),
        ("train.lr=abc", 'expected a number (the profile has 0.0001), found "abc"'),
        ("model.point.kernel_jitter=1", "expected true or false (the profile has true), found 1"),
        ("data.image_size=5", "expected a list (the profile has [48, 64]), found 5"),
        ("data.image_size=[48, x]", 'expected an integer (the profile has 48), found "x"'),
        ("model=3", "expected a config section, found 3"),
        ("data.image_size=[[6", "expected a YAML value after '=' (ParserError)"),
        ("eval.ransac_iterations=-5", "expected a whole number >= 1 and <= 2147483647, found -5"),
        ("eval.ransac_iterations=0", "expected a whole number >= 1 and <= 2147483647, found 0"),
        ("train.lr=-1", "expected a number > 0.0, found -1.0"),
        ("eval.ir_threshold=nan", "expected a finite number, found nan"),
        ("eval.rr_thresholds=[0.1,-1]", "expected a number > 0.0, found [0.1, -1.0]"),
        ("mincd.warmup_share=1.0", "expected a number >= 0.0 and < 1.0, found 1.0"),
        ("oracle.outliers=1.5", "expected a number >= 0.0 and <= 1.0, found 1.5"),
        ("diffpnp.min_correspondences=3", "expected a whole number >= 4, found 3"),
    ],
)
def test_override_of_another_type_or_out_of_range_is_an_input_error(override, message):
    with pytest.raises(InputError) as err:
        load_config("smoke", [override])
    assert str(err.value) == f"--set {override}: {message}"


def test_override_values_are_typed_like_the_profile():
    cfg = load_config(
        "smoke",
        [
            "train.lr=1e-4",
            "data.augment.jitter=0",
            "train.max_steps_per_epoch=null",
            "train.init=123",
        ],
    )
    assert cfg.train.lr == 1e-4 and isinstance(
        cfg.train.lr, float
    )  # "1e-4" is a string in YAML 1.1
    assert cfg.data.augment.jitter == 0.0 and isinstance(cfg.data.augment.jitter, float)
    assert cfg.train.max_steps_per_epoch is None  # null in the paper profile: the whole split
    assert cfg.train.init == "123"


def test_ranges_name_real_keys_and_the_edges_pass(tmp_path):
    from mincd_bench.config import RANGES

    paper = load_config("paper").to_dict()
    for dotted in RANGES:  # a typo in the table would never check anything
        node = paper
        for part in dotted.split("."):
            assert part in node, dotted
            node = node[part]
    for edge in (
        "eval.ransac_iterations=1",
        "oracle.outliers=1.0",
        "mincd.warmup_share=0.0",
        "data.num_workers=0",
        "train.max_steps_per_epoch=null",
    ):
        load_config("smoke", [edge])
    bad = tmp_path / "bad.yaml"  # a user's profile file is checked too
    bad.write_text("base: smoke\neval:\n  ransac_iterations: -2\n")
    with pytest.raises(InputError) as err:
        load_config(str(bad))
    assert (
        str(err.value)
        == f"profile {bad}: eval.ransac_iterations: expected a whole number >= 1 and <= "
        f"2147483647, found -2"
    )


# RunSpec._config_digest of these specs before data.max_depth and model.transformer.dropout moved
# from code into paper.yaml: the runs recorded before keep their ids. train.trunk_lr (null =
# train.lr, what every earlier run trained at) came later the same way; cpu sets it to 1e-5, so cpu
# runs at null keep the ids of before (tests/bench/test_records.py pins the cpu ids of now);
# mincd.keypoint_share likewise (null = s_th, what every earlier run selected K_P by; cpu sets a
# share); cpu's mincd.tau_px2 was 0.3125 (5 at 640 wide) before, and it had no stage 2
DIGESTS_BEFORE = [
    (
        "cpu",
        (
            "train.trunk_lr=null",
            "mincd.keypoint_share=null",
            "mincd.tau_px2=0.3125",
            "stage2.enabled=false",
        ),
        "a5bf686594435d80",
    ),
    ("paper", (), "968bb41bf6e33305"),
    (
        "cpu",
        (
            "mincd.tau_px2=1.0",
            "data.max_points=100",
            "train.trunk_lr=null",
            "mincd.keypoint_share=null",
            "stage2.enabled=false",
        ),
        "92b15851667a72b8",
    ),
    ("paper", ("mincd.tau_px2=1.0", "data.max_points=100"), "e116769524bb3eba"),
]


@pytest.mark.parametrize("profile, overrides, digest", DIGESTS_BEFORE)
def test_keys_moved_from_code_into_the_profile_keep_the_run_ids(profile, overrides, digest):
    from mincd_bench.bench.reporting.records import RunSpec

    spec = RunSpec("matr", ("chess",), ("fire",), profile=profile, overrides=overrides)
    assert spec._config_digest == digest


def test_a_later_key_at_another_value_is_another_config():
    from mincd_bench.bench.reporting.records import RunSpec

    def digest(*overrides):
        return RunSpec("matr", ("chess",), (), profile="cpu", overrides=overrides)._config_digest

    assert (
        digest("data.max_depth=6.0")
        == digest()
        != digest("data.max_depth=5.0")
        != digest("model.transformer.dropout=0.1")
    )


def test_a_numeric_key_that_is_null_in_the_profile_takes_a_number_in_exponent_form():
    # YAML 1.1 reads 3e-5 as a string; it was kept as one, and then refused by the range check
    assert load_config("paper", ["train.trunk_lr=3e-5"]).train.trunk_lr == 3e-5
    assert load_config("cpu", ["pretrain.lr=6e-5"]).pretrain.lr == 6e-5
    with pytest.raises(
        InputError,
        match=r"--set pretrain.lr=fast: expected a number or null \(the profile has null\), "
        r'found "fast"',
    ):
        load_config("cpu", ["pretrain.lr=fast"])


def test_identity_and_completed():
    from mincd_bench.config import LATER_KEYS, completed, identity

    assert LATER_KEYS == {
        "data.max_depth": 6.0,
        "model.transformer.dropout": 0.0,
        "train.trunk_lr": None,
        "pretrain.rooms": None,
        "pretrain.lr": None,
        "model.inputs": None,
        "data.image_normals": None,
        "mincd.keypoint_share": None,
    }
    assert "trunk_lr" not in identity(load_config("paper"))["train"]
    assert {"rooms", "lr"}.isdisjoint(
        identity(load_config("cpu"))["pretrain"]
    )  # the trunk's digest of before stays
    assert identity(load_config("cpu", ["pretrain.rooms=30-44"]))["pretrain"]["rooms"] == "30-44"
    assert identity(load_config("cpu"))["train"]["trunk_lr"] == 1e-5
    cfg = load_config("smoke", ["data.max_depth=4.5"])
    named = identity(cfg)
    assert named["data"]["max_depth"] == 4.5 and "dropout" not in named["model"]["transformer"]
    assert cfg.model.transformer.dropout == 0.0  # the caller's config is left whole
    saved = identity(
        load_config("smoke")
    )  # as a checkpoint from before the keys were in the profile holds it
    assert "max_depth" not in saved["data"]
    whole = load_config("smoke").to_dict()
    whole.pop("stage2")  # off: not part of a run's name
    whole["train"]["checkpoint_every_steps"] = (
        None  # how often a training saves: never part of its name
    )
    assert completed(saved) == whole
    assert completed({"eval": {"ransac_seed": 1}}) == {
        "eval": {"ransac_seed": 1}
    }  # no section: nothing to fill
    assert completed({"train": {"epochs": 1}}) == {
        "train": {"epochs": 1, "trunk_lr": None, "checkpoint_every_steps": None}
    }  # trains at train.lr


def test_max_depth_and_dropout_are_settable_and_checked():
    cfg = load_config("smoke", ["data.max_depth=3", "model.transformer.dropout=0.1"])
    assert cfg.data.max_depth == 3.0 and cfg.model.transformer.dropout == 0.1
    for bad, message in (
        ("data.max_depth=0", "expected a number > 0.0, found 0.0"),
        ("model.transformer.dropout=1", "expected a number >= 0.0 and < 1.0, found 1.0"),
    ):
        with pytest.raises(InputError) as err:
            load_config("smoke", [bad])
        assert str(err.value) == f"--set {bad}: {message}"


def test_a_training_from_a_trunk_starts_at_trunk_lr():
    """cpu fine-tunes the trunk at train.trunk_lr (1e-5: at lr 1e-4 the fine-tuning undoes what the
    trunk learned, docs/trunk.md); from scratch, or with trunk_lr null (paper), at train.lr."""
    from mincd_bench.models.trunk import lr_key, training_lr

    cases = {
        ("cpu", ()): ("trunk_lr", 1e-5),
        ("cpu", ("train.init=scratch",)): ("lr", 1e-4),
        ("cpu", ("train.trunk_lr=null", "stage2.enabled=false")): ("lr", 1e-4),
        ("paper", ()): ("lr", 1e-4),
        ("paper", ("train.init=results/trunk/matr-cpu.pt",)): ("lr", 1e-4),
        ("smoke", ()): ("lr", 1e-4),
        ("smoke", ("train.init=any.pt", "train.trunk_lr=3e-5")): ("trunk_lr", 3e-5),
    }
    assert {
        case: (lr_key(load_config(*case)), training_lr(load_config(*case))) for case in cases
    } == cases
