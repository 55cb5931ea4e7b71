"""The console of `table --jobs 2`: quiet workers, one progress display with the steps inside each
run."""

from __future__ import annotations

import io
import queue

from rich.console import Console
from rich.progress import Progress, TextColumn

from mincd_bench.bench.reporting.plan import Environment
from mincd_bench.bench.reporting.specs import DataSources, load_tables
from mincd_bench.bench.runner import run_tables
from mincd_bench.bench.running.progress import PoolDisplay

BANNERS = (
    "GPU available",
    "TPU available",
    "💡 Tip",
    "LeafSpec",
    "Trainer.fit` stopped",
    "Warning",
)


def test_two_jobs_print_no_banners_and_show_the_steps_inside_each_run(
    tiny_prepared, results_dir, capfd
):
    """A real smoke Table 6 (3 MinCD-Net runs on the box room) on two worker processes. Before this
    change every worker printed Lightning's GPU/TPU banners, its tip and a deprecation warning per
    Trainer (stderr), and nothing showed a run's progress."""
    out = io.StringIO()
    console = Console(file=out, force_terminal=True, width=250, color_system=None)
    env = Environment(DataSources(str(tiny_prepared), (("7scenes", str(tiny_prepared)),)), "smoke")
    report = run_tables(load_tables("6"), env, jobs=2, console=console, render=False)
    assert report.exit_code == 0 and len(report.outcome.records) == 3
    err = capfd.readouterr().err  # the workers' file descriptor 2 as well
    text = out.getvalue()
    assert [b for b in BANNERS if b in err + text] == []
    assert err == ""
    # the live display showed each run's training steps and its test batches ...
    for variant in ("mincd [lcorr]", "mincd [lcorr_key]"):
        assert (
            f"{variant} · train 7-Scenes office → test 7-Scenes (all scenes of the split) · seed 0 "
            f"· train epoch" in text
        )
    assert " · test " in text
    # ... and each validation line once, named by its run (2 epochs of the smoke profile, 3 runs)
    lines = [
        line for line in text.splitlines() if ": epoch " in line and "validation RR@0.05" in line
    ]
    assert (
        len({line.split(": epoch ")[0].strip() + line.split(": epoch ")[1][:3] for line in lines})
        == 6
    )


def test_pool_display_keeps_one_bar_per_run_in_flight():
    out = io.StringIO()
    bar = Progress(
        TextColumn("{task.description} {task.completed}/{task.total}"),
        console=Console(file=out, force_terminal=True, width=120, color_system=None),
        auto_refresh=False,
    )
    events: queue.Queue = queue.Queue()
    with bar:
        display = PoolDisplay(bar, events, {"a": "matr · office", "b": "bpnp · office"})
        display.handle(("progress", "a", "train epoch 1/8", 3, 240))
        display.handle(("progress", "b", "train epoch 2/8", 40, 240))
        display.handle(("progress", "a", "train epoch 1/8", 12, 240))
        assert [(t.description, t.completed, t.total) for t in bar.tasks] == [
            ("  matr · office · train epoch 1/8", 12, 240),
            ("  bpnp · office · train epoch 2/8", 40, 240),
        ]
        display.handle(("line", "a", "epoch 1/8: validation RR@0.05 0.000, IR 0.010, PIR 0.020"))
        display.finished("a")
        display.handle(("progress", "a", "test", 5, 7))  # late event of a finished run: no new bar
        assert [t.description for t in bar.tasks] == ["  bpnp · office · train epoch 2/8"]
    assert (
        "  matr · office: epoch 1/8: validation RR@0.05 0.000, IR 0.010, PIR 0.020\n"
        in out.getvalue()
    )
