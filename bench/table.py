"""The issue-19 table: one row per figure with its goal, its anchor and its "before".

Every ``bench/bench_<area>.py`` whose ``run()`` returns a key ``"issue19"`` gives
rows of this shape (:func:`row`)::

    {"row": "lattice, 2,000 panels, cold", "unit": "s",
     "now": {"min": .., "median": .., "max": .., "repeats": k},
     "anchor": {"name": "AeroSandbox VortexLatticeMethod", "min": .., ...} | None,
     "before": {"min": .., ...} | None,       # the previous code, in the same run
     "goal": "<= 0.2 s", "met": True, "load_average": [1, 5, 15 min]}

``bench/run.py`` gathers them into the results file and writes the same rows as
a Markdown table next to it (``bench/results/<machine>.md``), the table that
docs/benchmarks.md shows. A row's "now", "before" and "anchor" come from the
same run, alternated where the area can, so that they saw the same load.
"""

from __future__ import annotations

import os
import statistics


def summary(values) -> dict:
    """Min, median and max of repeated measurements (and how many)."""
    values = [float(v) for v in values]
    return {"min": min(values), "median": statistics.median(values), "max": max(values),
            "repeats": len(values)}


def row(name: str, *, unit: str, now, goal: str, met: bool, anchor=None, anchor_name: str = "",
        before=None, load_average=None) -> dict:
    """One table row; ``now``, ``before`` and ``anchor`` are lists of measurements or summaries."""
    as_summary = lambda v: v if isinstance(v, dict) or v is None else summary(v)  # noqa: E731
    anchor = as_summary(anchor)
    if anchor is not None:
        anchor = {"name": anchor_name, **anchor}
    return {"row": name, "unit": unit, "now": as_summary(now), "anchor": anchor, "before": as_summary(before),
            "goal": goal, "met": bool(met),
            "load_average": list(load_average) if load_average else [round(x, 2) for x in os.getloadavg()]}


def _figure(value: float, unit: str) -> str:
    if unit == "points/s":
        return f"{value:,.0f}"
    return f"{value:.3g}" if abs(value) < 100 else f"{value:,.0f}"


def _triple(s: dict | None, unit: str) -> str:
    if not s:
        return "—"
    return " / ".join(_figure(s[k], unit) for k in ("min", "median", "max"))


def markdown(rows: list, machine: dict) -> str:
    """The rows as a Markdown table (min / median / max), with the machine and its load."""
    load = machine.get("load_average")
    head = [f"Machine: {machine.get('cpu')}, {machine.get('cores')} cores, {machine.get('memory_gib')} GiB, "
            f"Python {machine.get('python')}; load average at the start {load} (1, 5, 15 min).", "",
            "| figure | unit | now (min / median / max) | before, same run | anchor, same run | goal | met | load |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        anchor = r.get("anchor")
        anchor_text = f"{anchor.get('name', '')}: {_triple(anchor, r['unit'])}" if anchor else "—"
        goal = r["goal"] if r.get("goal") is not None else "—"   # a figure shown beside a goal row
        met = "—" if goal == "—" else ("yes" if r["met"] else "**no**")
        head.append(f"| {r['row']} | {r['unit']} | {_triple(r['now'], r['unit'])} | "
                    f"{_triple(r.get('before'), r['unit'])} | {anchor_text} | {goal} | {met} | "
                    f"{r['load_average'][0]:.1f} |")
    return "\n".join(head) + "\n"


def time_process(command: list, *, cwd=None, env=None) -> dict:
    """Wall and CPU seconds and peak RSS (MiB) of one whole process (``check=True``).

    CPU and RSS come from ``wait4``'s resource usage of that child alone, so other
    children of the bench do not count.
    """
    import subprocess
    import time

    start = time.perf_counter()
    child = subprocess.Popen(command, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    stderr = child.stderr.read().decode(errors="replace")  # first: a child filling the pipe would never end
    child.stderr.close()
    _, status, usage = os.wait4(child.pid, 0)
    wall = time.perf_counter() - start
    child.returncode = os.waitstatus_to_exitcode(status)
    if child.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, command))} exited {child.returncode}: {stderr.strip()[-300:]}")
    return {"wall_s": wall, "cpu_s": usage.ru_utime + usage.ru_stime, "peak_rss_mib": usage.ru_maxrss / 1024}


def paired(commands: dict, *, repeats: int, **kwargs) -> dict:
    """Each named command ``repeats`` times, alternated (a, b, a, b, ...) so all see the same load.

    Returns ``{name: {"wall_s": summary, "cpu_s": summary, "peak_rss_mib": summary}}``.
    """
    runs = {name: [] for name in commands}
    for _ in range(repeats):
        for name, command in commands.items():
            runs[name].append(time_process(command, **kwargs))
    return {name: {key: summary([r[key] for r in rs]) for key in rs[0]} for name, rs in runs.items()}


#: The environment variable naming the checkout whose code is the "before" column: a
#: clone of an older commit with its own ``.venv`` (``make venv`` there). ``make bench``
#: sets it from ``bench/run.py --before DIR``; unset, no area times a "before".
BEFORE_ENV = "COEFPACK_BENCH_BEFORE"


def before_checkout():
    """The "before" checkout (a ``Path`` holding ``.venv/bin/python``), or None.

    None where the variable is unset or empty, the folder has no venv, or it is
    this very checkout (before and now would be the same code).
    """
    from pathlib import Path

    value = os.environ.get(BEFORE_ENV, "")
    if not value:
        return None
    tree, here = Path(value).resolve(), Path(__file__).resolve().parents[1]
    return tree if (tree / ".venv" / "bin" / "python").is_file() and tree != here else None


def before_python():
    """The "before" checkout's interpreter as a string, or None (:func:`before_checkout`)."""
    tree = before_checkout()
    return str(tree / ".venv" / "bin" / "python") if tree else None


def newest_release(campaign: str = "nacra17-demo"):
    """The newest committed release folder of ``campaign`` (by version number)."""
    from pathlib import Path

    folder = Path(__file__).resolve().parents[1] / "fits" / "releases" / campaign
    versions = [p for p in folder.iterdir() if (p / "manifest.json").exists()]
    return max(versions, key=lambda p: tuple(int(x) for x in p.name.split(".")))


def median_seconds(fn, repeat: int) -> float:
    """Median wall seconds of ``repeat`` calls of ``fn`` (rounded to 0.1 ms)."""
    import time

    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return round(statistics.median(times), 4)


def peak_rss_mib() -> float:
    """This process's peak resident memory (MiB) since it was started by ``exec``.

    Linux keeps ``getrusage``'s ``ru_maxrss`` across ``fork`` and ``exec``: a child
    of a large bench process reports the parent's size. ``VmHWM`` belongs to the
    address space, which ``exec`` replaces, so it is the child's own peak; where
    ``/proc`` is absent, ``ru_maxrss`` is the answer.
    """
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
