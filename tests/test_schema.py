"""The config schema (mincd_bench/schema.py): one place for every key's type, range and history."""

import pytest

from mincd_bench import schema
from mincd_bench.config import REFERENCE, _read_yaml, load_config
from mincd_bench.errors import InputError
from tests.test_pixel_scale import _flat


def test_the_paper_profile_holds_every_key_of_the_schema_and_no_other():
    assert sorted(_flat(_read_yaml(REFERENCE))) == sorted(schema.leaves())


def test_the_nullable_keys_are_the_ones_the_paper_leaves_null_and_the_documented_off():
    paper = _flat(_read_yaml(REFERENCE))
    nullable = {k for k, v in schema.leaves().items() if v.nullable}
    assert nullable == {k for k, v in paper.items() if v is None} | {"bpnp.max_jacobian_norm"}
    assert load_config("smoke", ["bpnp.max_jacobian_norm=null"]).bpnp.max_jacobian_norm is None


@pytest.mark.parametrize(
    "override, message",
    [
        ("train.grad_clip=abc", 'expected a number or null (the profile has null), found "abc"'),
        ("stage2.steps=1.5", "expected an integer or null (the profile has 4), found 1.5"),
        ("eval.test_max_pairs=true", "expected an integer or null (the profile has 2), found true"),
        ("bpnp.max_jacobian_norm=0", "expected a number > 0.0, found 0.0"),
    ],
)
def test_a_key_the_profile_leaves_null_is_typed_by_the_schema(override, message):
    with pytest.raises(InputError) as err:
        load_config("smoke", [override])
    assert str(err.value) == f"--set {override}: {message}"


def test_a_profile_file_number_in_exponent_form_is_a_number(tmp_path):
    own = tmp_path / "own.yaml"  # YAML 1.1 reads 1e-4 as a string
    own.write_text("base: smoke\ntrain:\n  lr: 1e-4\n  grad_clip: 2e1\n")
    cfg = load_config(str(own))
    assert (cfg.train.lr, cfg.train.grad_clip) == (1e-4, 20.0)
    assert isinstance(cfg.train.lr, float)


def test_a_section_given_on_the_command_line_is_checked_key_by_key():
    with pytest.raises(InputError) as err:
        load_config("smoke", ["loss.fine={log_scale: big}"])
    assert str(err.value) == (
        '--set loss.fine={log_scale: big}: loss.fine.log_scale: expected an integer, found "big"'
    )
    with pytest.raises(InputError) as err:
        load_config("smoke", ["loss.fine={scale: 2}"])
    assert str(err.value) == "--set loss.fine={scale: 2}: no config key 'loss.fine.scale'"
