"""How long ``report.pdf`` and its PNG files take: 1 and 2 drawing workers, medians.

Runs the stages of ``cstrctl run --quick`` (or the full run with ``--full``) once, then
writes the run's report ``--repeat`` times with each number of workers, alternating, into
temporary folders, and prints the median wall and CPU seconds (this process and its worker
processes, :func:`bench_run.cpu_seconds`), their ratio to one worker's, the pages and
the PDF's size, and the load average. The worker processes are started (and warm) before
the first write, as they are in a run after its closed loops. ``--pages`` prints instead,
per page, the median CPU seconds of making the figure, of its PNG (the layout and the
Agg draw) and of its PDF page, drawn in this process as ``Report.write`` draws them.

Run from the repository root::

    python benchmarks/bench_report.py            # the quick run's report, 3 repeats
    python benchmarks/bench_report.py --full --repeat 5
    python benchmarks/bench_report.py --pages    # where a report's drawing time goes
"""

from __future__ import annotations

import argparse
import itertools
import os
import statistics
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import matplotlib

matplotlib.use("Agg")

from bench_run import cpu_seconds
from joblib import Parallel, delayed

from cstrctl.reports import _render
from cstrctl.reports._pages import _to_page_size
from cstrctl.workflow import RunConfig, outputs, stages


def page_times(report, folder, dpi=100):
    """CPU seconds per page: (name, make, PNG, PDF), drawn as ``render_pages`` draws."""
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_pdf import PdfPages

    # no page_rc: a tree from before it (to measure before and after)
    rc = _render.page_rc() if hasattr(_render, "page_rc") else {}
    rows = []
    with PdfPages(os.path.join(folder, "pages.pdf")) as pdf:
        for name, page, png in report._pages:
            marks = [time.process_time()]
            with matplotlib.rc_context(rc):
                fig = page() if callable(page) else page
            marks.append(time.process_time())
            _to_page_size(fig)
            if png:
                _render.write_png(fig, os.path.join(folder, f"{name}.png"), dpi=dpi)
            _render._keep_layout(fig, laid_out=png)
            marks.append(time.process_time())
            pdf.savefig(fig)
            marks.append(time.process_time())
            plt.close(fig)
            rows.append((name, *(b - a for a, b in itertools.pairwise(marks))))
    return rows


def print_pages(result, summary, repeat):
    """Median CPU seconds per page over `repeat` writes, and their totals."""
    runs = []
    for _ in range(repeat):
        with tempfile.TemporaryDirectory() as folder:
            runs.append(page_times(outputs.build_report(result, summary), folder))
    print(f"{'page':<44}{'make s':>8}{'PNG s':>8}{'PDF s':>8}")
    totals = [0.0, 0.0, 0.0]
    for i, (name, *_) in enumerate(runs[0]):
        cells = [statistics.median(run[i][k] for run in runs) for k in (1, 2, 3)]
        totals = [a + b for a, b in zip(totals, cells, strict=True)]
        print(f"{name:<44}" + "".join(f"{c:>8.2f}" for c in cells))
    print(f"{'total (' + str(len(runs[0])) + ' pages)':<44}"
          + "".join(f"{c:>8.2f}" for c in totals) + f"   all {sum(totals):.2f}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true", help="the full run's report")
    parser.add_argument("--repeat", type=int, default=3, help="writes per worker count")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, stages.N_WORKERS])
    parser.add_argument("--pages", action="store_true",
                        help="CPU seconds per page (one process) instead of whole writes")
    args = parser.parse_args(argv)
    config = RunConfig() if args.full else RunConfig().quick()
    start = time.perf_counter()
    result = outputs.execute(config)
    result.metadata["quick"] = not args.full
    summary = outputs.summary_dict(result)
    print(f"stages of the {'full' if args.full else 'quick'} run: "
          f"{time.perf_counter() - start:.1f} s; load average "
          + " ".join(f"{x:.2f}" for x in os.getloadavg()))
    if args.pages:
        print_pages(result, summary, args.repeat)
        print("load average after " + " ".join(f"{x:.2f}" for x in os.getloadavg()))
        return
    Parallel(n_jobs=max(args.workers), backend="loky")(  # warm workers, as in a run
        delayed(os.getpid)() for _ in range(max(args.workers)))
    times = {n: ([], []) for n in args.workers}
    info = {}
    for _ in range(args.repeat):
        for n in args.workers:
            report = outputs.build_report(result, summary)
            with tempfile.TemporaryDirectory() as folder:
                wall, cpu = time.perf_counter(), cpu_seconds()
                written = report.write(folder, metadata={"Subject": "cstrctl run"},
                                       n_workers=n)
                times[n][0].append(time.perf_counter() - wall)
                times[n][1].append(cpu_seconds() - cpu)
                info[n] = (written["n_pages"], len(written["pngs"]),
                           os.path.getsize(written["pdf"]) / 1e3)
    base_wall = statistics.median(times[args.workers[0]][0])
    print(f"{'workers':>8}{'wall s':>9}{'CPU s':>9}{'wall ratio':>12}{'pages':>7}"
          f"{'PNGs':>6}{'PDF kB':>8}")
    for n, (walls, cpus) in times.items():
        wall = statistics.median(walls)
        print(f"{n:>8}{wall:>9.2f}{statistics.median(cpus):>9.2f}{wall / base_wall:>12.2f}"
              f"{info[n][0]:>7}{info[n][1]:>6}{info[n][2]:>8.0f}")
    print("load average after " + " ".join(f"{x:.2f}" for x in os.getloadavg()))


if __name__ == "__main__":
    main()
