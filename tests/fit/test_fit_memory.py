"""`faceskin fit` at the CLI's default map size (1024^2) under a memory cap, its lumitexel store on disk.

The session's small capture (8 cameras x 40 lights at 128^2) fitted at the
CLI defaults (``--size 1024``: ~0.55 M texture surfels, ~46 M samples) with
``--memory 0.2`` (GB), so that the lumitexel store goes to disk as it does for
a full dome capture at the defaults (16 x 150 at 512^2, ~0.6 G samples,
~10 GB). With the store on disk what the fit holds in memory does not grow
with the number of images (one tile's samples at a time, in parts): the
process's peak resident set is bounded by the maps, the surfels, the basis
and one tile. The full-size runs are in benchmarks/README.md ("pipeline.py").
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

PEAK_RSS_GB = 3.0
"""The cap: measured 2.0 GB on this capture (the fit of the default 16 x 150 capture at 512^2: benchmarks/README.md)."""


def _run_capped(args: list[str]) -> tuple[int, float, str]:
    """Run ``faceskin ARGS`` in a child; its exit status, peak RSS (GB) and output."""
    code = ("import json, resource, subprocess, sys; "
            "p = subprocess.run(sys.argv[1:], capture_output=True, text=True); "
            "print(json.dumps([p.returncode, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, "
            "p.stdout + p.stderr]))")
    exe = str(Path(sys.executable).with_name("faceskin"))
    out = subprocess.run([sys.executable, "-c", code, exe, *args], capture_output=True, text=True, check=True)
    rc, kb, text = json.loads(out.stdout.strip().splitlines()[-1])
    return rc, kb * 1024 / 1e9, text


def test_fit_at_the_default_size_stays_under_the_memory_cap(capture_path, tmp_path):
    out = tmp_path / "model"
    rc, peak_gb, text = _run_capped(["fit", str(capture_path), str(out), "--memory", "0.2"])
    print(text)
    print(f"peak RSS {peak_gb:.2f} GB")
    assert rc == 0, text
    assert "stored on disk" in text  # the store went to disk
    assert "lumitexels:" in text and "translucency + bake:" in text and "RSS" in text  # one line per stage
    assert peak_gb <= PEAK_RSS_GB
    assert (out / "model.json").is_file()
    assert not any(p.name.startswith(".faceskin-lumitexels-") for p in tmp_path.iterdir())  # removed
