"""The runner on the fake executor: planning and blocking, reuse, resume, parallel and submitit
runs, CLI."""

import time
from pathlib import Path

import pytest

from mincd_bench.bench.reporting.plan import Environment, RunKey, config_problem, plan_table
from mincd_bench.bench.reporting.records import RunSpec, find_record, record_path
from mincd_bench.bench.reporting.specs import DataSources, load_table, load_tables
from mincd_bench.bench.runner import run_tables
from mincd_bench.bench.running.placement import SlurmOptions
from tests.bench.fakes import executed, fake_execute


def permissive(profile, overrides, needs):
    """The config keys of the MinCD ablations do not exist yet: accept every override in these
    tests."""
    return None


@pytest.fixture(autouse=True)
def results_tmp(tmp_path, monkeypatch):
    monkeypatch.setenv("MINCD_RESULTS", str(tmp_path / "results"))
    monkeypatch.setenv("MINCD_FAKE_LOG", str(tmp_path / "executed.txt"))
    monkeypatch.delenv("MINCD_FAKE_FAIL", raising=False)
    monkeypatch.delenv("MINCD_FAKE_INTERRUPT_AT", raising=False)
    return tmp_path


def env(**kw):
    base = dict(profile="smoke", check_config=permissive)
    return Environment(**{**base, **kw})


def never(spec, progress=True):
    raise AssertionError(f"{spec.run_id} should have been reused")


def test_plan_specs_match_the_run_command_and_dedupe_the_oracle():
    plan = plan_table(load_table(1), env())
    spec = plan.runs[RunKey("matr", "office", "", 0)].spec
    assert spec == RunSpec(
        "matr", ("office",), (), "synthetic", "smoke", 0
    )  # = `mincd-bench run --train office`
    oracles = {r.spec.run_id for k, r in plan.runs.items() if k.method == "oracle"}
    assert len(oracles) == 1 and len(plan.distinct()) == 13
    o = plan.runs[RunKey("oracle", "chess", "gt_1px", 0)].spec
    assert o.train == () and o.overrides == ("oracle.noise_px=1.0", "oracle.outliers=0.0")


def test_cross_dataset_runs_name_their_test_data():
    plan = plan_table(load_table(2), env())
    spec = plan.runs[RunKey("mincd", "scan", "", 0)].spec
    assert (
        spec.data == "synthetic"
        and spec.test_data == "synthetic-scannet-like"
        and spec.train == ("kitchen",)
    )
    # Table 3's ScanNet runs are Table 2's (same ids, run once)
    t3 = plan_table(load_table(3), env())
    assert t3.runs[RunKey("mincd", "scan", "", 0)].spec.run_id == spec.run_id


def test_blocked_reasons():
    plan = plan_table(
        load_table(2),
        env(
            sources=DataSources("/data/7scenes", (("7scenes", "/data/7scenes"),)),
            scene_lister=lambda src: {"train": ["redkitchen"], "test": ["redkitchen"]},
        ),
    )
    assert (
        plan.runs[RunKey("bpnp", "rgbd", "", 0)].reason
        == "needs the RGB-D Scenes V2 path (--data-rgbdv2 PATH)"
    )
    assert (
        plan.runs[RunKey("matr", "scan", "", 0)].reason
        == "needs the ScanNet path (--data-scannet PATH)"
    )
    assert (
        plan.runs[RunKey("oracle", "self", "gt_1px", 0)].reason
        == "needs the self-collected (RealSense) path (--data-realsense PATH)"
    )


def test_real_scene_names_are_resolved_or_blocked():
    def lister(src):
        return {"train": ["redkitchen"], "test": ["redkitchen"]}

    plan = plan_table(
        load_table(1),
        env(sources=DataSources("/data/7s", (("7scenes", "/data/7s"),)), scene_lister=lister),
    )
    assert plan.runs[RunKey("matr", "kitchen", "", 0)].spec.train == ("redkitchen",)
    chess = plan.runs[RunKey("matr", "chess", "", 0)]
    assert (
        chess.status == "blocked"
        and "scene `chess` is not in the train split of /data/7s" in chess.reason
    )


def test_config_problems_block_with_the_key():
    assert config_problem("smoke", ("oracle.noise_px=1.0",)) is None
    why = config_problem("smoke", ("oracle.no_such_key=1",))
    assert "no_such_key" in why and "profile smoke" in why
    assert (
        config_problem("smoke", (), ("oracle.nothing_here",))
        == "needs config `oracle.nothing_here` (set it in the profile)"
    )
    plan = plan_table(load_table(7), env(check_config=config_problem))
    superpoint = plan.runs[
        RunKey("mincd", "office", "superpoint", 0)
    ]  # weights are null (or mincd has no config)
    assert superpoint.status == "blocked" and "mincd" in superpoint.reason
    assert plan.runs[RunKey("mincd", "office", "", 0)].status == "todo"


@pytest.mark.parametrize("number", range(1, 9))
def test_every_table_runs_on_smoke_with_the_fake(number, results_tmp):
    tables = load_tables(str(number))
    report = run_tables(tables, env(), executor=fake_execute, progress=False)
    assert report.exit_code == 0 and not report.outcome.failures
    ran = executed(results_tmp / "executed.txt")
    planned = {r.spec.run_id for r in report.plans[0].distinct() if r.status != "blocked"}
    assert set(ran) == planned and len(ran) == len(planned)
    assert report.timing().startswith(f"executed {len(planned)} runs in ")
    for path in report.outputs[number]:
        assert path.is_file() and path.stat().st_size > 0
    md = report.outputs[number][1].read_text()
    assert f"# Table {number}" in md and "smoke" in md
    again = run_tables(tables, env(), executor=never, progress=False, render=False)
    assert again.reused == planned and not again.outcome.records


def test_resume_after_interrupt_runs_only_the_missing(results_tmp, monkeypatch):
    tables = load_tables("1")
    monkeypatch.setenv("MINCD_FAKE_INTERRUPT_AT", "4")
    with pytest.raises(KeyboardInterrupt):
        run_tables(tables, env(), executor=fake_execute, progress=False)
    first = executed(results_tmp / "executed.txt")
    assert len(first) == 4 and all(find_record_by_id(results_tmp, i) for i in first)
    monkeypatch.delenv("MINCD_FAKE_INTERRUPT_AT")
    report = run_tables(tables, env(), executor=fake_execute, progress=False)
    second = executed(results_tmp / "executed.txt")[4:]
    assert report.reused == set(first) and not set(second) & set(first)
    assert len(first) + len(second) == 13


def find_record_by_id(results_tmp: Path, run_id: str) -> bool:
    return (results_tmp / "results" / "runs" / run_id / "record.json").is_file()


def test_failed_run_is_reported_and_retried(results_tmp, monkeypatch):
    monkeypatch.setenv("MINCD_FAKE_FAIL", "bpnp")
    report = run_tables(load_tables("8"), env(), executor=fake_execute, progress=False)
    assert report.exit_code == 1 and len(report.outcome.failures) == 1
    ((run_id, error),) = report.outcome.failures.items()
    assert "fake failure of bpnp" in error
    assert (results_tmp / "results" / "runs" / run_id / "error.txt").is_file()
    assert "failed [" in report.outputs[8][1].read_text()
    assert any("1 failed" in line for line in report.summary())
    monkeypatch.delenv("MINCD_FAKE_FAIL")
    again = run_tables(load_tables("8"), env(), executor=fake_execute, progress=False)
    assert set(again.outcome.records) == {run_id}


def test_parallel_local_processes(results_tmp):
    start = time.perf_counter()
    report = run_tables(load_tables("6"), env(), executor=fake_execute, jobs=2, progress=False)
    assert len(report.outcome.records) == 3 and not report.outcome.failures
    for plan in report.plans:
        for run in plan.runs.values():
            assert record_path(run.spec).is_file()
    assert time.perf_counter() - start < 60


def test_submitit_local_executor(results_tmp):
    pytest.importorskip("submitit")
    report = run_tables(
        load_tables("7"),
        env(),
        executor=fake_execute,
        jobs=2,
        launcher="submitit-local",
        progress=False,
        slurm=SlurmOptions(poll_s=0.2, timeout_min=5),
    )
    assert not report.outcome.failures, report.outcome.failures
    assert len(report.outcome.records) == 5
    assert all(find_record(r.spec) is not None for r in report.plans[0].distinct())


def test_dry_run_executes_nothing(results_tmp, capsys):
    from rich.console import Console

    run_tables(load_tables("1"), env(), executor=fake_execute, progress=False)  # records exist now
    report = run_tables(
        load_tables("all"),
        env(check_config=config_problem),
        dry_run=True,
        executor=never,
        console=Console(width=200),
    )
    out = capsys.readouterr().out
    assert (
        "exists" in out and "would run" in out and "needs config `mincd.superpoint_weights`" in out
    )
    assert not report.outcome.records and len(report.summary()) == 8


def test_cli_dry_run_and_bad_data(results_tmp, capsys, monkeypatch):
    from mincd_bench.cli import main

    assert main(["table", "3", "--dry-run", "--profile", "smoke"]) == 0
    out = capsys.readouterr().out
    assert "table 3" in out and "what each table could and could not run" in out
    assert main(["table", "1", "--data", str(results_tmp / "missing"), "--dry-run"]) == 2
    assert "expected `synthetic` or an existing prepared dataset folder" in capsys.readouterr().err
    (results_tmp / "notes.txt").write_text(
        "not a dataset"
    )  # a path that exists but holds no prepared data
    assert main(["table", "3", "--data-rgbdv2", str(results_tmp / "notes.txt"), "--dry-run"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"error: --data-rgbdv2 {results_tmp / 'notes.txt'}: expected `synthetic` or an existing "
        f"prepared dataset folder (`mincd-bench data prepare` writes one), found no metadata/*.pkl"
    ]
    assert main(["table", "12", "--dry-run"]) == 2


def test_cli_runs_and_exits_non_zero_on_a_failed_run(results_tmp, capsys, monkeypatch):
    from mincd_bench.bench.running import launchers
    from mincd_bench.cli import main

    monkeypatch.setattr(launchers, "execute", fake_execute)
    monkeypatch.setenv("MINCD_FAKE_FAIL", "matr")
    assert main(["table", "4", "--profile", "smoke"]) == 1
    out = capsys.readouterr().out
    assert (
        "3/4 runs have records (3 run now), 1 failed" in out and "executed 4 runs" in out
    )  # MATR, +SN, +Diff. PnP, +MinCD-Net
    assert (results_tmp / "results" / "tables" / "table4.md").is_file()
