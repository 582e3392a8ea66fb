"""Headless Chromium, driven over the DevTools protocol with the standard library only: a
page opened, given time to draw, and its screenshot taken, as a person would see it.

Chromium runs as root here (CI too), with no GPU. Rerun's web viewer asks for WebGPU,
which finds no adapter, and falls back to WebGL2: headless Chromium 156 gives it through
ANGLE on SwiftShader's Vulkan (the CPU's renderer) with no flag at all; ``FLAGS`` ask for
that renderer by name all the same (``--use-angle=swiftshader``, and
``--enable-unsafe-swiftshader``, which Chromium wants for WebGL on SwiftShader outside
headless), beside the flags that keep a browser from reaching out. A software renderer's
frame costs about as many pixels as the window has: 1000 x 650 keeps a screenshot within
seconds on a loaded 2-core machine (1400 x 900 took 75 to 97 s). It runs in a session of
its own, ended by its group's id (``Browser.close``)."""
from __future__ import annotations

import base64
import json
import os
import shutil
import signal
import socket
import struct
import subprocess
import tempfile
import time
import urllib.request

FLAGS = ["--headless", "--no-sandbox", "--no-first-run", "--disable-quic",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
         "--window-size=1000,650", "--hide-scrollbars"]


def chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class DevTools:
    """One websocket to a page target: ``call`` sends a command and returns its result."""

    def __init__(self, ws_url: str, timeout: float = 300.0):
        rest = ws_url.split("://", 1)[1]
        hostport, path = rest.split("/", 1)
        host, port = hostport.rsplit(":", 1)
        self.sock = socket.create_connection((host, int(port)), timeout=timeout)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET /{path} HTTP/1.1\r\nHost: {hostport}\r\nUpgrade: websocket\r\n"
                           f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                           f"Sec-WebSocket-Version: 13\r\n\r\n").encode())
        head = b""
        while b"\r\n\r\n" not in head:
            head += self.sock.recv(1)
        if b" 101 " not in head.split(b"\r\n", 1)[0]:
            raise ConnectionError(f"no websocket: {head[:80]!r}")
        self.next_id = 0

    def _send(self, text: str) -> None:
        data, mask = text.encode(), os.urandom(4)
        n = len(data)
        head = bytes([0x81]) + (bytes([0x80 | n]) if n < 126 else
                                bytes([0x80 | 126]) + struct.pack(">H", n) if n < 65536 else
                                bytes([0x80 | 127]) + struct.pack(">Q", n))
        self.sock.sendall(head + mask + bytes(b ^ mask[k % 4] for k, b in enumerate(data)))

    def _exact(self, n: int) -> bytes:
        out = b""
        while len(out) < n:
            chunk = self.sock.recv(n - len(out))
            if not chunk:
                raise ConnectionError("the browser closed the websocket")
            out += chunk
        return out

    def _recv(self) -> str:
        message = b""
        while True:
            b0, b1 = self._exact(2)
            n = b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", self._exact(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", self._exact(8))[0]
            message += self._exact(n)
            if b0 & 0x80:  # the last fragment
                return message.decode()

    def call(self, method: str, **params) -> dict:
        self.next_id += 1
        self._send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:
            reply = json.loads(self._recv())
            if reply.get("id") == self.next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})

    def close(self) -> None:
        self.sock.close()


class Browser:
    """A headless Chromium of its own (profile, port, session); ``open`` a page in it."""

    def __init__(self, flags=FLAGS):
        self.profile = tempfile.mkdtemp(prefix="chromium-")
        self.port = _free_port()
        self.proc = subprocess.Popen(
            [chromium(), *flags, f"--user-data-dir={self.profile}",
             f"--remote-debugging-port={self.port}", "about:blank"],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            start_new_session=True)
        self.tools = None
        limit = time.monotonic() + 120
        while self.tools is None:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{self.port}/json/list",
                                            timeout=2) as r:
                    pages = [t for t in json.load(r) if t.get("type") == "page"]
                if pages:
                    self.tools = DevTools(pages[0]["webSocketDebuggerUrl"])
            except OSError:
                pass
            if self.tools is None:
                if time.monotonic() > limit or self.proc.poll() is not None:
                    self.close()
                    raise RuntimeError("headless chromium did not start")
                time.sleep(0.3)

    def open(self, url: str) -> None:
        self.tools.call("Page.enable")
        self.tools.call("Page.navigate", url=url)

    def screenshot(self, path) -> None:
        png = base64.b64decode(self.tools.call("Page.captureScreenshot", format="png")["data"])
        with open(path, "wb") as f:
            f.write(png)

    def evaluate(self, expression: str):
        return self.tools.call("Runtime.evaluate", expression=expression,
                               returnByValue=True).get("result", {}).get("value")

    def close(self) -> None:
        if self.tools is not None:
            self.tools.close()
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait()
        shutil.rmtree(self.profile, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
