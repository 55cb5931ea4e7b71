"""Every table's runs against the real profiles (test_runner.py plans with a permissive config
check).

Each run of every table, under each profile, must plan with the real ``config_problem``: its
overrides name keys of that profile with values of the right type. The one run a table may block for
its config is Table 7's SuperPoint row, which needs weights nobody can download here. On the smoke
profile every planned run's method is built, so the method's own checks (detector names, ranges)
see the table's overrides too.
"""

import pytest

from mincd_bench.bench.reporting.plan import Environment, plan_table
from mincd_bench.bench.reporting.specs import load_tables
from mincd_bench.config import load_config, parse_override
from mincd_bench.methods import PAPER_NAMES, method_class

NEEDS_WEIGHTS = "needs config `mincd.superpoint_weights` (set it in the profile)"


def planned(profile):
    for table in load_tables("all"):
        for key, run in plan_table(table, Environment(profile=profile)).runs.items():
            yield table.number, key, run


def value_at(cfg, dotted):
    node = cfg
    for part in dotted:
        node = node[part]
    return node


@pytest.mark.parametrize("profile", ["smoke", "cpu", "paper"])
def test_every_table_run_applies_to_the_profile(profile):
    blocked, checked = [], set()
    for number, key, run in planned(profile):
        if run.status == "blocked":
            blocked.append((number, key.variant, run.reason))
            continue
        cfg = load_config(profile, list(run.spec.overrides))
        for text in run.spec.overrides:  # each override holds in the resolved config, as parsed
            keys, value = parse_override(text)
            assert value_at(cfg, keys) == value, (number, key, text)
        checked.add((number, key.variant))
    assert blocked == [(7, "superpoint", NEEDS_WEIGHTS)]
    declared = {(t.number, v) for t in load_tables("all") for v in t.variants}
    assert declared - {v for v in checked if v[1]} == {
        (7, "superpoint")
    }  # every other variant was applied


def test_every_table_run_builds_its_method_on_the_smoke_profile():
    built = set()
    for _number, key, run in planned("smoke"):
        if run.status == "blocked" or (key.method, run.spec.overrides) in built:
            continue
        cfg = load_config("smoke", list(run.spec.overrides))
        method_class(key.method)(
            cfg if key.method == "oracle" else cfg.to_dict()
        )  # the oracle is no LightningModule
        built.add((key.method, run.spec.overrides))
    assert {m for m, _ in built} == set(PAPER_NAMES)
