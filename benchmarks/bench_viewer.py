"""Frame rate of the browser player (flocknav view) with 10,000 drones, in headless Chromium.

Records a WVEM alignment run of N drones (default 10,000, the paper's density, every 2nd of
400 steps: 201 frames), writes its page, opens it in Debian's chromium through Playwright,
plays it with a new frame drawn on every display frame, and measures the rate in the page
from ``requestAnimationFrame`` timestamps: fps = (callbacks - 1) / (last - first). Each
mode (arrows, points, arrows with trails) is measured for ``--seconds`` after a warm-up.

    .venv/bin/python benchmarks/bench_viewer.py                 # ~1 min on 2 cores
    .venv/bin/python benchmarks/bench_viewer.py --drones 50000 --seconds 3
    .venv/bin/python benchmarks/bench_viewer.py --synthetic     # no simulation

Headless Chromium rasterises the canvas in software (no GPU): a laptop's browser, with GPU
canvas, is at least as fast. 60 fps is the display's rate, the most rAF gives.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from pathlib import Path

MEASURE = """async ([seconds, arrows, trails]) => {
  const set = (id, on) => {
    const el = document.getElementById(id);
    el.checked = on; el.dispatchEvent(new Event("change"));
  };
  set("arrows", arrows); set("trails", trails);
  const fl = window.flocknav;
  fl.setSpeed("max"); document.getElementById("loop").click(); fl.seek(0); fl.play();
  const run = (ms) => new Promise((done) => {
    const ts = [];
    const s0 = fl.stats();
    const cb = (t) => {
      ts.push(t);
      if (t - ts[0] < ms) requestAnimationFrame(cb);
      else {
        const s1 = fl.stats();
        const gaps = ts.slice(1).map((v, k) => v - ts[k]).sort((a, b) => a - b);
        done({
          fps: (ts.length - 1) / ((ts[ts.length - 1] - ts[0]) / 1000),
          drawn: (s1.draws - s0.draws) / ((ts[ts.length - 1] - ts[0]) / 1000),
          js_ms: (s1.drawMs - s0.drawMs) / Math.max(1, s1.draws - s0.draws),
          p95_ms: gaps[Math.floor(0.95 * (gaps.length - 1))],
        });
      }
    };
    requestAnimationFrame(cb);
  });
  await run(500);  // warm-up
  const result = await run(seconds * 1000);
  fl.pause(); document.getElementById("loop").click();
  return result;
}"""


def recording(drones: int, synthetic: bool):
    import flocknav as fn
    from flocknav.trajectory import Trajectory

    if synthetic:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
        from tests.test_viewer import big_traj

        return big_traj(drones, 201)
    box = math.sqrt(drones / fn.PAPER_DENSITY)
    trials = fn.run_trials(
        fn.AlignmentParams.for_model("wvem", agents=drones, box=box),
        fn.RunParams(threshold=None, max_steps=400, record_every=2),
        trials=1, seed=0, workers=1,
    )  # fmt: skip
    return Trajectory.from_trials(trials)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", type=int, default=10_000)
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--synthetic", action="store_true", help="drifting drones, no run")
    parser.add_argument("--width", type=int, default=1280, help="viewport width (px)")
    parser.add_argument("--height", type=int, default=900, help="viewport height (px)")
    parser.add_argument("--chromium", default=os.environ.get("FLOCKNAV_CHROMIUM",
                                                             "/usr/bin/chromium"))  # fmt: skip
    args = parser.parse_args()
    if not Path(args.chromium).exists():
        sys.exit(f"no Chromium at {args.chromium}: apt-get install chromium")
    from playwright.sync_api import sync_playwright

    from flocknav.viewer import write_view

    begin = time.perf_counter()
    traj = recording(args.drones, args.synthetic)
    out = Path(tempfile.mkdtemp()) / "bench.html"
    page = write_view(traj, out)
    print(f"page: {page.frames} frames x {page.drones} drones, {page.size / 1e6:.1f} MB "
          f"({time.perf_counter() - begin:.1f} s to record and write)")  # fmt: skip
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=args.chromium)
        tab = browser.new_page(viewport={"width": args.width, "height": args.height})
        errors: list[str] = []
        tab.on("pageerror", lambda e: errors.append(str(e)))
        begin = time.perf_counter()
        tab.goto(out.as_uri())
        tab.wait_for_function("window.flocknav !== undefined")
        opened = time.perf_counter() - begin
        print(f"chromium {browser.version} (headless, software canvas), viewport "
              f"{args.width} x {args.height}; page open in {opened:.2f} s")  # fmt: skip
        print(f"{'mode':18s} {'rAF fps':>8s} {'drawn/s':>8s} {'JS ms':>7s} {'p95 gap ms':>11s}")
        for mode, arrows, trails in (("arrows", True, False), ("points", False, False),
                                     ("arrows + trails", True, True)):  # fmt: skip
            r = tab.evaluate(MEASURE, [args.seconds, arrows, trails])
            print(f"{mode:18s} {r['fps']:8.1f} {r['drawn']:8.1f} {r['js_ms']:7.2f} "
                  f"{r['p95_ms']:11.1f}")  # fmt: skip
        browser.close()
    if errors:
        sys.exit(f"page errors: {errors}")


if __name__ == "__main__":
    main()
