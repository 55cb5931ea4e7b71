"""Pixel quantities stated once at 640 wide and derived for ``data.image_size``
(mincd_bench/pixel_scale.py).

tests/config/<profile>.json are the resolved configs from before the derivation (each profile
stated its own radii then): the cpu and paper profiles must resolve to them key for key (their run
ids hash them), smoke to them with its radii now derived from its 64-px width instead of inherited
from cpu's 160 (all but data.matching_radius_2d, which smoke states: 20 at 640 wide, 2 px at 64).
cpu's and smoke's hold train.trunk_lr 1e-5 since cpu.yaml set it, and mincd.keypoint_share 0.28
since cpu.yaml set that, and mincd.tau_px2 21 (at 640 wide) since cpu.yaml set that (each a
deliberate change of their ids).
"""

import json
from pathlib import Path

import pytest

from mincd_bench.config import LATER_KEYS, NOT_IDENTITY, identity, load_config
from mincd_bench.errors import InputError
from mincd_bench.pixel_scale import PIXEL_KEYS, scale_pixels

SNAPSHOTS = Path(__file__).parent / "config"

# smoke before (cpu's values, inherited at 48x64) -> now (the paper's x 64/640, tau x (64/640)^2)
SMOKE_BEFORE = {
    "data.matching_radius_2d": 2.0,
    "eval.ransac_reprojection_px": 2.0,
    "loss.fine.positive_radius_2d": 2.0,
    "loss.fine.negative_radius_2d": 3.0,
    "mincd.tau_px2": 0.3125,
    "mincd.metric_radius_px": 0.75,
    "mincd.official_key_disks_px": [0.25, 0.75],
}
SMOKE_NOW = {
    "data.matching_radius_2d": 2.0,
    "eval.ransac_reprojection_px": 0.8,
    "loss.fine.positive_radius_2d": 0.8,
    "loss.fine.negative_radius_2d": 1.2,
    "mincd.tau_px2": 0.21,
    "mincd.metric_radius_px": 0.3,
    "mincd.official_key_disks_px": [0.1, 0.3],
}


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in d.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[prefix + key] = value
    return out


STAGE2_KEYS = {
    "stage2.enabled",
    "stage2.steps",
    "stage2.val_every",
    "stage2.lr",
    "stage2.own_lr",
    "stage2.lr_gamma",
}


def _named(cfg) -> dict:
    """The flat resolved config without what never names a run while stage 2 is off (the stage2
    section, :data:`NOT_IDENTITY`); checks those are exactly the keys set aside."""
    flat = _flat(cfg.to_dict())
    aside = {k for k in flat if k.startswith("stage2.") or k in NOT_IDENTITY}
    assert aside == STAGE2_KEYS | set(NOT_IDENTITY) and flat["stage2.enabled"] is False
    return {k: v for k, v in flat.items() if k not in aside}


def _text(d: dict) -> str:  # what a digest reads: 2 and 2.0 differ
    return json.dumps(d, sort_keys=True)


@pytest.mark.parametrize("profile", ["cpu", "paper"])
def test_cpu_and_paper_resolve_to_their_snapshots(profile):
    snapshot = json.loads((SNAPSHOTS / f"{profile}.json").read_text())
    cfg = load_config(
        profile, ["stage2.enabled=false"]
    )  # cpu's stage 2 came later (a deliberate change of its ids)
    assert _text(json.loads(_text(identity(cfg)))) == _text(snapshot)  # what names a run: unchanged
    # the resolved dict itself: the snapshot plus the keys that were defaults in code, at those
    # defaults where the snapshot does not state them
    assert _text(_named(cfg)) == _text({**LATER_KEYS, **_flat(snapshot)})


def test_smoke_derives_its_radii_from_its_own_width():
    snapshot = _flat(json.loads((SNAPSHOTS / "smoke.json").read_text()))
    assert {k: snapshot[k] for k in SMOKE_BEFORE} == SMOKE_BEFORE
    assert _text(_named(load_config("smoke"))) == _text({**LATER_KEYS, **snapshot, **SMOKE_NOW})


def test_profile_files_state_pixels_once_at_640_wide():
    paper = _flat(load_config("paper").to_dict())
    root = Path(__file__).resolve().parent.parent / "experiments" / "profiles"
    stated = {
        name: [k for k in PIXEL_KEYS if f"{k.rsplit('.', 1)[1]}:" in (root / name).read_text()]
        for name in ("cpu.yaml", "smoke.yaml")
    }
    assert stated == {"cpu.yaml": ["mincd.tau_px2"], "smoke.yaml": ["data.matching_radius_2d"]}
    assert load_config("smoke").data.matching_radius_2d == 2.0  # its 20 at 640 wide
    assert {k: paper[k] for k in PIXEL_KEYS} == {
        "data.matching_radius_2d": 8.0,
        "eval.ransac_reprojection_px": 8.0,
        "loss.fine.positive_radius_2d": 8.0,
        "loss.fine.negative_radius_2d": 12.0,
        "mincd.tau_px2": 5.0,
        "mincd.metric_radius_px": 3.0,
        "mincd.official_key_disks_px": [1.0, 3.0],
        "mincd.min_distance_px": None,
        "oracle.noise_px": 0.0,
    }


def test_an_image_size_override_rescales_every_pixel_key_not_set():
    cfg = load_config("cpu", ["data.image_size=[240, 320]", "eval.ransac_reprojection_px=3"])
    assert cfg.data.matching_radius_2d == 4.0 and cfg.loss.fine.negative_radius_2d == 6.0
    assert (
        cfg.mincd.tau_px2 == 5.25 and cfg.mincd.metric_radius_px == 1.5
    )  # cpu.yaml's 21 at 640 wide
    assert cfg.mincd.official_key_disks_px == [0.5, 1.5]
    assert cfg.eval.ransac_reprojection_px == 3.0  # a --set value is the value in use, at any size


def test_a_pixel_key_set_on_the_command_line_is_the_value_in_use():
    cfg = load_config(
        "cpu", ["mincd.tau_px2=1", "mincd.official_key_disks_px=[2, 4]", "oracle.noise_px=1.0"]
    )
    assert (
        cfg.mincd.tau_px2 == 1.0
        and cfg.mincd.official_key_disks_px == [2.0, 4.0]
        and cfg.oracle.noise_px == 1.0
    )
    assert cfg.mincd.metric_radius_px == 0.75  # the others derived as before
    section = load_config("cpu", ["loss.fine={positive_radius_2d: 5.0, negative_radius_2d: 7.0}"])
    fine = load_config("cpu").loss.fine
    assert section.loss.fine == {
        **fine,
        "positive_radius_2d": 5.0,
        "negative_radius_2d": 7.0,
    }  # a section given a mapping: merged, its values as given
    assert fine["positive_radius_2d"] == 2.0  # the profile's 8 at 640 wide, derived at 160


@pytest.mark.parametrize(
    "override, message",
    [
        ("mincd.tau_px2=-1", "expected a number > 0.0, found -1.0"),
        ("data.matching_radius_2d=abc", 'expected a number (the profile has 8.0), found "abc"'),
    ],
)
def test_a_bad_pixel_override_says_which_scale_it_is_at(override, message):
    with pytest.raises(InputError) as err:
        load_config("cpu", [override])
    assert str(err.value) == (
        f"--set {override}: {message} (a pixel key's --set value is px at the run's "
        "data.image_size; profile files state it at 640 wide)"
    )


def test_a_profile_file_states_pixels_at_640_wide(tmp_path):
    mine = tmp_path / "mine.yaml"
    mine.write_text(
        "base: paper\ndata:\n  image_size: [60, 80]\n  matching_radius_2d: 10.0\n"
        "mincd:\n  min_distance_px: 16\neval:\n  ransac_reprojection_px: 32.0\n"
    )
    cfg = load_config(str(mine))
    assert (
        cfg.data.matching_radius_2d == 1.25
        and cfg.mincd.min_distance_px == 2.0
        and cfg.mincd.tau_px2 == 0.078125
    )
    assert cfg.eval.ransac_reprojection_px == 4.0
    bad = tmp_path / "bad.yaml"
    bad.write_text("base: paper\ndata:\n  image_size: [60, 0]\n")
    with pytest.raises(InputError) as err:
        load_config(str(bad))
    assert str(err.value) == (
        f"profile {bad}: data.image_size: expected [H, W], two whole numbers > 0 "
        "(the pixel radii scale with W), found [60, 0]"
    )


def test_the_products_are_rounded_once():
    cfg = scale_pixels(
        {
            "data": {"image_size": [48, 64], "matching_radius_2d": 0.1},
            "mincd": {"tau_px2": 3.0, "official_key_disks_px": [1, 3.0]},
        },
        (),
        "here",
    )
    # 0.1 * 64 / 640 and 3 * 64**2 / 640**2 as exact fractions, one rounding each (0.1 * 0.1 in
    # floats is 0.010000000000000002)
    assert cfg == {
        "data": {"image_size": [48, 64], "matching_radius_2d": 0.01},
        "mincd": {"tau_px2": 0.03, "official_key_disks_px": [0.1, 0.3]},
    }
