"""The committed cpu-profile trunk: its bytes match its record, and it loads into the cpu profile's
MATR."""

import json

import torch

from mincd_bench.config import load_config
from mincd_bench.methods.base import MatrMethod
from mincd_bench.models.trunk import (
    init_path,
    load_trunk_into,
    record_path_of,
    sha256_file,
    trunk_path,
)


def test_committed_trunk_matches_its_record_and_loads_into_the_cpu_profile():
    weights = trunk_path("cpu")
    record = json.loads(record_path_of(weights).read_text())
    assert init_path(load_config("cpu")) == weights  # the cpu profile starts from it
    assert sha256_file(weights) == record["sha256"]
    model = MatrMethod(load_config("cpu"))
    blob = load_trunk_into(model, weights)
    assert blob["steps"] == record["steps"] == record["curve"][-1]["step"]
    assert blob["neighbor_limits"] == record["neighbor_limits"]
    assert record["parameters"] == sum(p.numel() for p in model.model.parameters())
    got = model.model.state_dict()
    assert all(
        torch.equal(got[k].half(), v)
        for k, v in blob["state_dict"].items()
        if v.is_floating_point()
    )
