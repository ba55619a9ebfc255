"""`tensejax.report.reproduce` runs its groups of sections side by side, the first in the caller's process,
the others in processes of their own: what comes back is what one process running them in turn gives
(rows and figures in the report's order, whichever section ends first), the other processes use the
caller's compilation cache, and an error in a section reaches the caller.
The sections here are stand-ins (the real ones compile the engine's programs for minutes: `tensejax
reproduce` is the main job, not a test); they are found by name in the new processes, which import this
module."""

import json
import os
import time

import jax
import pytest

from tensejax import report
from tensejax.report.context import row


def slow(ctx):
    """Ends after `quick` has written its figure (so: in another process, or after it)."""
    waited = time.perf_counter()
    while not os.path.exists(os.path.join(ctx.out, "quick.png")):
        if time.perf_counter() - waited > 120:
            raise RuntimeError("quick never ran")
        time.sleep(0.01)
    return [_row("slow", ctx)], ["slow.png"]


def quick(ctx):
    for name in ("quick.png", "quick.pdf"):
        open(os.path.join(ctx.out, name), "w").close()
    return [_row("quick", ctx)], ["quick.png", "quick.pdf"]


def after(ctx):
    return [_row("after", ctx)], []


def failing(ctx):
    raise ValueError("section failed on purpose")


def _row(name, ctx):
    where = {"pid": os.getpid(), "cache": jax.config.jax_compilation_cache_dir, "out": ctx.out}
    return row(name, "a stand-in", "-", json.dumps(where), True, "")


@pytest.fixture
def sections(monkeypatch):
    def use(*groups, order=None):
        monkeypatch.setattr(report, "SECTIONS", order or [s for group in groups for s in group])
        monkeypatch.setattr(report, "GROUPS", [list(group) for group in groups])

    return use


@pytest.mark.parametrize("jobs", [1, 7])  # 7: two processes, one per group
def test_sections_in_processes_give_what_one_process_gives(sections, tmp_path, jobs):
    sections([quick, after], [slow], order=[quick, slow, after])  # a group need not be contiguous
    done = report.reproduce(str(tmp_path), jobs=jobs)
    assert [r["claim"] for r in done["rows"]] == ["quick", "slow", "after"]  # the report's order
    assert done["figures"] == ["quick.png", "quick.pdf", "slow.png"]
    where = [json.loads(r["tensejax"]) for r in done["rows"]]
    assert [w["pid"] == os.getpid() for w in where] == [True, jobs == 1, True]
    assert all(w["cache"] == jax.config.jax_compilation_cache_dir and w["out"] == str(tmp_path) for w in where)
    assert done["meta"]["jobs"] == min(jobs, 2) and set(done["meta"]["seconds"]) == {"quick", "slow", "after", "total"}
    written = json.loads((tmp_path / "report.json").read_text())
    assert [r["claim"] for r in written["rows"]] == ["quick", "slow", "after"]
    assert "| 2 | slow |" in (tmp_path / "report.md").read_text()


def test_an_error_in_a_section_process_reaches_the_caller(sections, tmp_path):
    sections([quick], [failing])
    with pytest.raises(ValueError, match="section failed on purpose"):
        report.reproduce(str(tmp_path), jobs=2)
    with pytest.raises(ValueError, match="jobs must be at least 1"):
        report.reproduce(str(tmp_path), jobs=0)


def test_the_groups_hold_every_section_once():
    grouped = [s for group in report.GROUPS for s in group]
    assert sorted(grouped, key=report.SECTIONS.index) == report.SECTIONS
