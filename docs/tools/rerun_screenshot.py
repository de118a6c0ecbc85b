"""Screenshot of a recording in the rerun web viewer, headless: what a person sees when they open it.

    pip install playwright            # the Python package only; it drives the system Chromium
    apt-get install chromium          # (Debian) or any Chromium; pass --chromium PATH
    python docs/tools/rerun_screenshot.py runs/real_sim.rrd docs/rerun_layout.png

Serves the file with `rerun --serve-web` on loopback, opens the viewer in headless Chromium with software WebGL
(SwiftShader), waits for the viewer's wasm to load and the recording to stream in, and saves the page.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
import urllib.request


def main(argv=None) -> int:
    from agents.cli import Parser

    p = Parser(prog="python docs/tools/rerun_screenshot.py", description=__doc__.split("\n\n")[0])
    p.add_argument("rrd")
    p.add_argument("out")
    p.add_argument("--chromium", default=shutil.which("chromium") or shutil.which("chromium-browser"))
    p.add_argument("--wait-s", type=float, default=90.0, help="time for the viewer to load and lay out [s]")
    p.add_argument("--size", default="1600x1000")
    p.add_argument("--at", type=float, default=None,
                   help="pause and click the collapsed time panel's bar at this fraction of it after the wait (default: "
                        "leave the viewer where the recording's blueprint puts it)")
    p.add_argument("--web-port", type=int, default=9090)
    p.add_argument("--grpc-port", type=int, default=9876)
    a = p.parse_args(argv)
    if not a.chromium:
        p.error("no Chromium found; install one (apt-get install chromium) or pass --chromium PATH")
    from playwright.sync_api import sync_playwright

    w, h = (int(v) for v in a.size.split("x"))
    srv = subprocess.Popen(["rerun", "--serve-web", a.rrd, "--web-viewer-port", str(a.web_port), "--port", str(a.grpc_port),
                            "--bind", "127.0.0.1"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                           start_new_session=True)  # `rerun` starts the viewer binary as a child: stop the group
    try:
        base = f"http://127.0.0.1:{a.web_port}"
        for _ in range(100):
            try:
                urllib.request.urlopen(base, timeout=1)
                break
            except OSError:
                time.sleep(0.3)
        url = f"{base}/?url=rerun%2Bhttp://127.0.0.1:{a.grpc_port}/proxy&renderer=webgl"
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=a.chromium, args=[
                "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist"])
            page = browser.new_page(viewport={"width": w, "height": h})
            page.goto(url)
            page.wait_for_timeout(a.wait_s * 1000)
            if a.at is not None:
                page.keyboard.press("Space")  # pause the playback
                bar_left, bar_right, bar_y = 0.184 * w, 0.87 * w, 0.986 * h  # the collapsed time panel's bar
                page.mouse.click(bar_left + a.at * (bar_right - bar_left), bar_y)
                page.wait_for_timeout(20_000)
            page.screenshot(path=a.out, timeout=180_000)  # software WebGL draws a frame slowly
            browser.close()
    finally:
        os.killpg(srv.pid, signal.SIGTERM)
        srv.wait(10)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
