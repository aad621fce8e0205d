"""How fast, and in how much memory, a large demonstrations CSV loads.

    python -m benchmarks.bench_load --out docs/bench-load.json

Data: a generated CSV of ``--rows`` samples (default 5 million) in a temporary folder:
``demo,t,x,y,label``, 1,000 demonstrations of 5,000 samples each, values written with
``repr`` (17 significant digits, as ``save_demos`` writes them), two labels. Each run
loads it with :func:`negfb_control.data.load_demos` in a fresh subprocess, which reports
its own wall time and, as it ends, its maximum resident set size
(``resource.getrusage(RUSAGE_SELF).ru_maxrss``): the peak of the whole process, so it
counts everything the loader held, numpy's buffers included. The resident size of a subprocess
that only imports the package is given beside it. Medians over ``--repeats`` runs.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from negfb_control.io import atomic_write_json

TARGETS = {"seconds": 10.0, "peak_mb": 1024.0}

_LOAD = """
import json, resource, sys, time
from negfb_control.data import load_demos
t0 = time.perf_counter()
demos = load_demos(sys.argv[1])
seconds = time.perf_counter() - t0
print(json.dumps({"seconds": seconds, "demos": len(demos), "rows": sum(d.n_steps for d in demos.demos),
                  "peak_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}))
"""
_IMPORT = """
import json, resource
import negfb_control.data
print(json.dumps({"peak_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}))
"""


def write_csv(path: Path, rows: int, per_demo: int = 5000, seed: int = 0) -> int:
    """Write ``rows`` samples of planar demonstrations to ``path``; returns its size in bytes."""
    rng = np.random.default_rng(seed)
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("demo,t,x,y,label\n")
        for start in range(0, rows, per_demo):
            n = min(per_demo, rows - start)
            demo = start // per_demo
            t = np.linspace(0.0, 2.5, n)
            x = np.column_stack([t * 4.0, np.sin(t) * (1 if demo % 2 else -1)]) + rng.normal(
                0, 0.01, (n, 2)
            )
            label = "over" if demo % 2 else "under"
            fh.write(
                "".join(
                    f"{demo},{a!r},{b!r},{c!r},{label}\n"
                    for a, b, c in zip(t.tolist(), x[:, 0].tolist(), x[:, 1].tolist(), strict=True)
                )
            )
    return path.stat().st_size


def _child(code: str, *args: str) -> dict:
    """Run ``code`` in a fresh interpreter on this checkout's package; what it prints (JSON)."""
    root = str(Path(__file__).resolve().parents[1])
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")]))
    )
    done = subprocess.run(
        [sys.executable, "-c", code, *args], check=True, capture_output=True, text=True, env=env
    )
    return json.loads(done.stdout)


def run(rows: int = 5_000_000, repeats: int = 3) -> dict[str, object]:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "demos.csv"
        t0 = time.perf_counter()
        size = write_csv(path, rows)
        written_s = time.perf_counter() - t0
        import_mb = _child(_IMPORT)["peak_kb"] / 1024.0
        seconds, peaks = [], []
        for _ in range(repeats):
            out = _child(_LOAD, str(path))
            if out["rows"] != rows:
                raise RuntimeError(f"loaded {out['rows']} rows, wrote {rows}")
            seconds.append(out["seconds"])
            peaks.append(out["peak_kb"] / 1024.0)
    return {
        "rows": rows,
        "demos": out["demos"],
        "file_mb": size / 2**20,
        "write_s": written_s,
        "median_s": statistics.median(seconds),
        "seconds": seconds,
        "peak_mb": max(peaks),
        "peaks_mb": peaks,
        "import_only_mb": import_mb,
        "targets": TARGETS,
        "repeats": repeats,
        "machine": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "processor": platform.machine(),
        },
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/bench-load.json"))
    parser.add_argument("--rows", type=int, default=5_000_000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    results = run(args.rows, args.repeats)
    atomic_write_json(args.out, results)
    print(
        f"{results['rows']:,} rows ({results['file_mb']:.0f} MB, {results['demos']} demonstrations): "
        f"median {results['median_s']:.2f} s, peak {results['peak_mb']:.0f} MB "
        f"(import alone {results['import_only_mb']:.0f} MB)"
    )
    print(f"written: {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
