"""Settings are checked before any compute: non-finite numbers, RANSAC's C-int bounds, an empty
``rr_thresholds``, and a profile file's keys, section types and value types (as ``--set`` checks
them)."""

from __future__ import annotations

import pytest

from mincd_bench.bench.reporting.rescore import check_settings
from mincd_bench.config import load_config
from mincd_bench.errors import InputError


def _error(profile: str, *overrides: str) -> str:
    with pytest.raises(InputError) as err:
        load_config(profile, list(overrides))
    return str(err.value)


@pytest.mark.parametrize(
    "text, found",
    [
        ("train.lr=.inf", "inf"),
        ("train.lr=nan", "nan"),
        ("train.lr=-.inf", "-inf"),
        ("train.trunk_lr=inf", "inf"),
        ("data.max_depth=.nan", "nan"),
        ("model.transformer.dropout=.inf", "inf"),
    ],
)
def test_a_non_finite_number_for_a_float_setting_is_rejected(text, found):
    assert _error("smoke", text) == f"--set {text}: expected a finite number, found {found}"


def test_a_non_finite_number_in_a_list_setting_is_rejected():
    assert (
        _error("smoke", "eval.rr_thresholds=[0.05, .inf]")
        == "--set eval.rr_thresholds=[0.05, .inf]: expected a finite number, found inf"
    )


@pytest.mark.parametrize("key", ["eval.ransac_iterations", "bpnp.ransac_iterations"])
def test_ransac_iterations_are_bounded_to_what_opencv_takes(key):
    assert (
        load_config("smoke", [f"{key}=2147483647"])[key.split(".")[0]]["ransac_iterations"]
        == 2147483647
    )
    assert (
        _error("smoke", f"{key}=2147483648")
        == f"--set {key}=2147483648: expected a whole number >= 1 and <= 2147483647, found "
        f"2147483648"
    )
    assert (
        _error("smoke", f"{key}=99999999999")
        == f"--set {key}=99999999999: expected a whole number >= 1 and <= 2147483647, found "
        f"99999999999"
    )


@pytest.mark.parametrize("key", ["eval.ransac_seed", "bpnp.ransac_seed"])
def test_ransac_seeds_are_bounded_to_a_c_int(key):
    assert (
        _error("smoke", f"{key}=2147483648")
        == f"--set {key}=2147483648: expected a whole number >= 0 and <= 2147483647, found "
        f"2147483648"
    )


def test_rescore_bounds_iterations_and_seed():
    with pytest.raises(InputError) as err:
        check_settings(99999999999, None, None)
    assert (
        str(err.value)
        == "--ransac-iterations 99999999999: expected an integer >= 1 and <= 2147483647"
    )
    with pytest.raises(InputError) as err:
        check_settings(None, None, 99999999999999999999)
    assert (
        str(err.value) == "--seed 99999999999999999999: expected an integer >= 0 and <= 2147483647"
    )
    check_settings(2147483647, 8.0, 2147483647)


def test_empty_rr_thresholds_are_rejected_at_load():
    assert (
        _error("smoke", "eval.rr_thresholds=[]")
        == "--set eval.rr_thresholds=[]: expected a non-empty list of numbers (a number > 0.0), "
        "found []"
    )


def _profile(tmp_path, text: str) -> str:
    path = tmp_path / "mine.yaml"
    path.write_text("base: smoke\n" + text)
    return str(path)


@pytest.mark.parametrize(
    "text, expected",
    [
        ("train:\n  epochz: 3\n", "no config key 'train.epochz'"),
        ("train:\n  max_steps_per_epok: 3\n", "no config key 'train.max_steps_per_epok'"),
        ("evall:\n  ir_threshold: 0.1\n", "no config section 'evall'"),
        ("model:\n  point:\n    voxel: 0.1\n", "no config key 'model.point.voxel'"),
    ],
)
def test_an_unknown_key_in_a_profile_file_is_rejected_naming_the_file(tmp_path, text, expected):
    path = _profile(tmp_path, text)
    assert _error(path) == f"{path}: {expected}"


@pytest.mark.parametrize(
    "text, where, expected",
    [
        ("eval: 5\n", "eval", "expected a config section, found 5"),
        ("train: [1, 2]\n", "train", "expected a config section, found [1, 2]"),
        (
            "train:\n  epochs: abc\n",
            "train.epochs",
            'expected an integer (the profile has 20), found "abc"',
        ),
        ("train:\n  lr: .inf\n", "train.lr", "expected a finite number, found inf"),
        (
            "train:\n  epochs: {a: 1}\n",
            "train.epochs",
            'expected an integer (the profile has 20), found {"a": 1}',
        ),
        (
            "eval:\n  rr_thresholds: []\n",
            "eval.rr_thresholds",
            "expected a non-empty list of numbers (a number > 0.0), found []",
        ),
    ],
)
def test_a_profile_file_s_section_and_value_types_are_checked(tmp_path, text, where, expected):
    path = _profile(tmp_path, text)
    message = _error(path)
    assert (
        message == f"{path}: {where}: {expected}"
        or message == f"profile {path}: {where}: {expected}"
    )


def test_the_built_in_profiles_pass_their_own_checks():
    assert [load_config(p)["profile"] for p in ("paper", "cpu", "smoke")] == [
        "paper",
        "cpu",
        "smoke",
    ]


def test_a_run_seed_beyond_a_c_int_is_one_usage_line(capsys):
    from mincd_bench.cli import main

    assert main(["run", "--method", "matr", "--train", "chess", "--seed", "99999999999"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        "error: mincd-bench run: Invalid value for '--seed': Input should be less than or equal to "
        "2147483647 (see 'mincd-bench run --help')"
    ]
