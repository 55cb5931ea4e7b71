"""A first run or table on the synthetic default: what it renders, said before it starts."""

from __future__ import annotations

from mincd_bench.bench.reporting.records import RunSpec
from mincd_bench.bench.running import execute as execute_mod
from mincd_bench.cli import main


def test_a_run_reads_its_train_scenes_train_sequences_and_its_test_scenes_tests():
    runs = [
        RunSpec("matr", ("office",), (), "synthetic", "cpu", 0),
        RunSpec("mincd", ("chess",), (), "synthetic", "cpu", 0),
        RunSpec("oracle", (), (), "synthetic", "cpu", 0),
        RunSpec(
            "mincd", ("kitchen",), (), "synthetic", "cpu", 0, test_data="synthetic-scannet-like"
        ),
    ]
    assert execute_mod.data_needs(runs[:1]) == {
        "synthetic-7scenes": {"train": ("office",), "test": None}
    }
    assert execute_mod.data_needs(runs) == {
        "synthetic-7scenes": {"train": ("chess", "kitchen", "office"), "test": None},
        "synthetic-scannet-like": {"test": None},
    }
    assert execute_mod.data_needs([RunSpec("oracle", (), ("fire",), "synthetic", "cpu", 0)]) == {
        "synthetic-7scenes": {"test": ("fire",)}
    }
    assert (
        execute_mod.data_needs([RunSpec("matr", ("office",), (), "/data/7scenes", "cpu", 0)]) == {}
    )


def test_a_run_renders_what_it_reads_before_training(monkeypatch):
    order = []
    monkeypatch.setattr(
        "mincd_bench.data.render_plan.ensure_synthetic",
        lambda name, progress=True, need=None: order.append(("data", name, need)),
    )
    monkeypatch.setattr(
        execute_mod, "train_and_test", lambda spec, *a, **k: order.append(("train",))
    )
    execute_mod.execute(RunSpec("matr", ("office",), (), "synthetic", "cpu", 0))
    assert order == [
        ("data", "synthetic-7scenes", {"train": ("office",), "test": None}),
        ("train",),
    ]


def test_dry_run_announces_the_render(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("MINCD_DATA", str(tmp_path / "data"))
    monkeypatch.setenv("MINCD_RESULTS", str(tmp_path / "results"))
    from mincd_bench.data import render_plan

    monkeypatch.setattr(render_plan, "load", lambda: 0.0)  # the estimate below sees the same load
    assert main(["table", "1", "--dry-run"]) == 0
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if x.startswith("data first · "))
    assert line == (
        f"data first · synthetic-7scenes: rendering 15600 of its 17200 frames, the 156 sequences "
        f"asked for (chess, kitchen 1-32; fire, heads, pumpkin, stairs 5-13; office 1-56), at "
        f"640x480 in 2 processes into {tmp_path}/data/synthetic-7scenes"
    )
    from mincd_bench.data.render_plan import plan_synthetic

    minutes = round(
        plan_synthetic(
            "synthetic", {"train": ("chess", "kitchen", "office"), "test": None}
        ).estimate_s(0.0)
        / 60
    )
    assert f"  about {minutes} min here (rates of a 2-core CPU, none measured here" in out
    assert "safe to interrupt: a rerun continues where it stopped" in out
    assert not (tmp_path / "data").exists()  # a dry run renders nothing


def test_the_table_runner_renders_first_only_for_an_executor_that_asks(monkeypatch, tmp_path):
    from mincd_bench.bench.reporting.plan import PlannedRun, RunKey
    from mincd_bench.bench.running.launchers import execute_runs
    from tests.bench.fakes import fake_execute

    monkeypatch.setenv("MINCD_RESULTS", str(tmp_path / "results"))
    spec = RunSpec("matr", ("office",), (), "synthetic", "smoke", 0)
    todo = [PlannedRun(RunKey("matr", "office", "", 0), spec, "todo")]
    calls = []

    def executor(spec, progress=True):
        calls.append("run")
        return fake_execute(spec, progress)

    executor.data_step = lambda specs, progress: calls.append(("data", [s.run_id for s in specs]))
    execute_runs(todo, executor, progress=False)
    assert calls == [("data", [spec.run_id]), "run"]
    assert execute_mod.execute.data_step is execute_mod.ensure_run_data  # the default executor asks
    assert not hasattr(fake_execute, "data_step")  # the runner tests' fake renders nothing
