"""Headless Chromium for the browser tests: screenshots of a loopback page through the
DevTools protocol (the page is polled until it has drawn, within a bound).

Flags: ``--headless=new --use-angle=swiftshader --enable-unsafe-swiftshader`` (WebGL on
the CPU: no GPU on CI), loopback only (a proxy that goes nowhere, the DevTools port on
127.0.0.1), a fresh profile per run.
"""

from __future__ import annotations

import asyncio
import base64
import shutil
import subprocess
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import aiohttp
import cv2
import numpy as np

FLAGS = ("--headless=new", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
         "--no-sandbox", "--no-first-run", "--no-default-browser-check",
         "--disable-background-networking", "--disable-component-update",
         "--proxy-server=127.0.0.1:9", "--proxy-bypass-list=127.0.0.1;localhost",
         "--remote-debugging-address=127.0.0.1", "--remote-debugging-port=0")  # fmt: skip


DEBUG_DIR: Path | None = None


def chromium_path() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        found = shutil.which(name)
        if found:
            return found
    return None


def colours(png: bytes) -> int:
    """Distinct colours (5 bits a channel) in a screenshot; 0 if it does not decode."""
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        return 0
    return len(np.unique((img[::2, ::2] // 8).reshape(-1, 3), axis=0))


def colourful(png: bytes, min_colours: int = 400) -> bool:
    """The page has drawn: many distinct colours (a blank or loading page has a few)."""
    return colours(png) >= min_colours


async def _screenshot(binary: str, url: str, size: tuple[int, int], timeout_s: float,
                      ready: Callable[[bytes], bool], settle_s: float) -> bytes:  # fmt: skip
    profile = Path(tempfile.mkdtemp(prefix="codrone-chromium-"))
    proc = await asyncio.create_subprocess_exec(
        binary, *FLAGS, f"--user-data-dir={profile}", f"--window-size={size[0]},{size[1]}",
        "about:blank", stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL)  # fmt: skip
    deadline = time.monotonic() + timeout_s
    try:
        port_file = profile / "DevToolsActivePort"
        while not port_file.exists() or not port_file.read_text().strip():
            if time.monotonic() > deadline or proc.returncode is not None:
                raise TimeoutError("chromium did not open its DevTools port")
            await asyncio.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        async with aiohttp.ClientSession() as http:
            async with http.get(f"http://127.0.0.1:{port}/json/list") as r:
                pages = [t for t in await r.json() if t.get("type") == "page"]
            async with http.ws_connect(pages[0]["webSocketDebuggerUrl"], max_msg_size=0) as ws:
                ids = iter(range(1, 1_000_000))

                async def call(method: str, **params: object) -> dict:
                    i = next(ids)
                    await ws.send_json({"id": i, "method": method, "params": params})
                    while True:
                        msg = await asyncio.wait_for(ws.receive_json(), deadline - time.monotonic())
                        if msg.get("id") == i:
                            return msg.get("result", {})

                await call("Page.navigate", url=url)
                png = b""
                while time.monotonic() < deadline:
                    await asyncio.sleep(1.0)
                    shot = await call("Page.captureScreenshot", format="png")
                    png = base64.b64decode(shot["data"])
                    if DEBUG_DIR is not None:
                        (DEBUG_DIR / f"shot-{time.monotonic():.0f}.png").write_bytes(png)
                    if ready(png):
                        # Drawn: give the panels a moment to fill in, then the final shot.
                        await asyncio.sleep(settle_s)
                        shot = await call("Page.captureScreenshot", format="png")
                        return base64.b64decode(shot["data"])
                return png
    finally:
        proc.terminate()
        try:
            await asyncio.wait_for(proc.wait(), 10.0)
        except TimeoutError:
            proc.kill()
            await proc.wait()
        shutil.rmtree(profile, ignore_errors=True)


def screenshot(
    url: str, size: tuple[int, int] = (1400, 900), timeout_s: float = 90.0,
    ready: Callable[[bytes], bool] = colourful, settle_s: float = 4.0,
) -> bytes:  # fmt: skip
    """A PNG of ``url`` once ``ready`` says it has drawn (or the last one at the bound)."""
    binary = chromium_path()
    if binary is None:
        raise FileNotFoundError("chromium is not installed")
    return asyncio.run(_screenshot(binary, url, size, timeout_s, ready, settle_s))
