"""The documentation site builds, serves and renders in a real browser.

Builds the mkdocs site (``mkdocs build --strict``) into a temporary folder, serves it on
localhost, opens the home page and the environment page in headless Chromium (driven over the
Chrome DevTools protocol by the small websocket client below), and checks that the pages render
with their figures loaded, that search finds "violations" (in the search index and in the search
box), and saves a screenshot of each page into ``$QF_SCREENSHOTS`` (default: a
``docs-screenshots`` folder under the test's tmp dir).

Needs the docs extra (``pip install -e ".[docs]"``) and Debian's ``chromium``; skipped without them.
"""

from __future__ import annotations

import base64
import functools
import http.server
import json
import os
import shutil
import socket
import struct
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = Path("/usr/bin/chromium")

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(shutil.which("mkdocs") is None and not (Path(sys.executable).parent / "mkdocs").exists(),
                       reason="mkdocs missing: pip install -e '.[docs]'"),
    pytest.mark.skipif(not CHROMIUM.exists(), reason="/usr/bin/chromium missing: apt-get install -y chromium"),
]


class DevTools:
    """A minimal Chrome DevTools protocol client over one websocket (RFC 6455, text frames)."""

    def __init__(self, ws_url: str, timeout_s: float = 30.0) -> None:
        rest = ws_url.split("://", 1)[1]
        hostport, path = rest.split("/", 1)
        host, port = hostport.split(":")
        self.sock = socket.create_connection((host, int(port)), timeout=timeout_s)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET /{path} HTTP/1.1\r\nHost: {hostport}\r\nUpgrade: websocket\r\n"
                           f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                           "Sec-WebSocket-Version: 13\r\n\r\n").encode())
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise ConnectionError("devtools closed the connection during the handshake")
            head += chunk
        if b" 101 " not in head.split(b"\r\n", 1)[0]:
            raise ConnectionError(f"websocket handshake refused: {head[:200]!r}")
        self.buf = head.split(b"\r\n\r\n", 1)[1]
        self.next_id = 0
        self.events: list[dict] = []

    def _recv_exact(self, n: int) -> bytes:
        while len(self.buf) < n:
            chunk = self.sock.recv(1 << 20)
            if not chunk:
                raise ConnectionError("devtools closed the connection")
            self.buf += chunk
        out, self.buf = self.buf[:n], self.buf[n:]
        return out

    def _send(self, text: str) -> None:
        data = text.encode()
        n = len(data)
        header = bytes([0x81])
        if n < 126:
            header += bytes([0x80 | n])
        elif n < 1 << 16:
            header += bytes([0x80 | 126]) + struct.pack(">H", n)
        else:
            header += bytes([0x80 | 127]) + struct.pack(">Q", n)
        mask = os.urandom(4)
        self.sock.sendall(header + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))

    def _recv_message(self) -> dict:
        message = b""
        while True:
            b0, b1 = self._recv_exact(2)
            n = b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", self._recv_exact(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", self._recv_exact(8))[0]
            payload = self._recv_exact(n)
            if b0 & 0x0F == 0x8:
                raise ConnectionError("devtools closed the websocket")
            if b0 & 0x0F in (0x9, 0xA):  # ping / pong: not expected from Chromium; ignore
                continue
            message += payload
            if b0 & 0x80:
                return json.loads(message)

    def call(self, method: str, **params) -> dict:
        self.next_id += 1
        self._send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:
            msg = self._recv_message()
            if msg.get("id") == self.next_id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self.events.append(msg)

    def wait_event(self, method: str, timeout_s: float = 30.0) -> dict:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for i, msg in enumerate(self.events):
                if msg.get("method") == method:
                    return self.events.pop(i)
            self.events.append(self._recv_message())
        raise TimeoutError(f"no {method} within {timeout_s} s")

    def evaluate(self, expression: str):
        res = self.call("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in res:
            raise RuntimeError(f"{expression[:80]}: {res['exceptionDetails']}")
        return res["result"].get("value")

    def close(self) -> None:
        self.sock.close()


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    out = tmp_path_factory.mktemp("site")
    mkdocs = shutil.which("mkdocs") or str(Path(sys.executable).parent / "mkdocs")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    proc = subprocess.run([mkdocs, "build", "--strict", "--site-dir", str(out)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out


@pytest.fixture(scope="module")
def server(site):
    handler = functools.partial(_QuietHandler, directory=str(site))
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}"
    httpd.shutdown()
    httpd.server_close()


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format, *args):  # noqa: A002 (the base class's name)
        pass


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    profile = tmp_path_factory.mktemp("chromium-profile")
    proc = subprocess.Popen(
        [str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-dev-shm-usage",
         f"--user-data-dir={profile}", "--remote-debugging-port=0", "--window-size=1280,900", "about:blank"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        port_file = profile / "DevToolsActivePort"
        deadline = time.monotonic() + 60
        while not (port_file.exists() and port_file.read_text().strip()):
            if proc.poll() is not None or time.monotonic() > deadline:
                pytest.fail("chromium did not open its DevTools port")
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:
            pages = [t for t in json.load(r) if t.get("type") == "page"]
        devtools = DevTools(pages[0]["webSocketDebuggerUrl"])
        devtools.call("Page.enable")
        devtools.call("Runtime.enable")
        yield devtools
        devtools.close()
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="module")
def shots(tmp_path_factory) -> Path:
    folder = Path(os.environ["QF_SCREENSHOTS"]) if os.environ.get("QF_SCREENSHOTS") else (
        tmp_path_factory.mktemp("docs") / "docs-screenshots")
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def _open(browser: DevTools, url: str) -> None:
    browser.events.clear()
    browser.call("Page.navigate", url=url)
    browser.wait_event("Page.loadEventFired", timeout_s=60)
    deadline = time.monotonic() + 30  # lazy images: wait until every <img> is complete
    while not browser.evaluate("Array.from(document.images).every(i => i.complete)"):
        if time.monotonic() > deadline:
            break
        time.sleep(0.1)


def _images(browser: DevTools) -> list[dict]:
    return browser.evaluate(
        "Array.from(document.querySelectorAll('article img')).map(i => "
        "({src: i.getAttribute('src'), w: i.naturalWidth, complete: i.complete}))")


def _screenshot(browser: DevTools, path: Path) -> Path:
    height = browser.evaluate("Math.min(document.documentElement.scrollHeight, 6000)")
    browser.call("Emulation.setDeviceMetricsOverride", width=1280, height=int(height), deviceScaleFactor=1,
                 mobile=False)
    data = browser.call("Page.captureScreenshot", format="png", captureBeyondViewport=True)["data"]
    browser.call("Emulation.clearDeviceMetricsOverride")
    path.write_bytes(base64.b64decode(data))
    assert path.stat().st_size > 10_000, f"{path} is suspiciously small"
    return path


def test_home_page_renders_with_its_figure(browser, server, shots):
    _open(browser, server + "/")
    assert "quad-formation" in browser.evaluate("document.title")
    images = _images(browser)
    assert any("env_render.png" in i["src"] for i in images), images
    assert all(i["w"] > 0 for i in images), f"images that did not load: {[i for i in images if not i['w']]}"
    assert browser.evaluate("document.querySelector('article table') !== null")
    print(_screenshot(browser, shots / "home.png"))


def test_environment_page_renders_the_spec(browser, server, shots):
    _open(browser, server + "/environment/")
    text = browser.evaluate("document.querySelector('article').innerText")
    for heading in ("Action Space", "Observation Space", "Rewards", "Episode End", "Arguments", "Version History"):
        assert heading in text, heading
    assert "thrust_torque" in text and "translational" in text
    assert browser.evaluate("document.querySelectorAll('article table').length") >= 5
    print(_screenshot(browser, shots / "environment.png"))


def test_scenario_page_shows_its_picture(browser, server, shots):
    _open(browser, server + "/environment/scenarios/paper/")
    images = _images(browser)
    assert any("scenario_paper.png" in i["src"] for i in images), images
    assert all(i["w"] > 0 for i in images), images
    print(_screenshot(browser, shots / "scenario_paper.png"))


def test_search_finds_violations(site, browser, server, shots):
    index = json.loads((site / "search" / "search_index.json").read_text())
    hits = [d["location"] for d in index["docs"] if "violations" in d["text"].lower()]
    assert hits, "no page of the search index mentions violations"
    _open(browser, server + "/")
    # type into mkdocs-material's search box, as a user would; its worker loads the index
    found = browser.evaluate("""new Promise(resolve => {
        const input = document.querySelector('input[data-md-component=search-query]');
        if (!input) { resolve(-1); return; }
        document.querySelector('label[for=__search]')?.click();
        input.focus();
        input.value = 'violations';
        input.dispatchEvent(new Event('input', {bubbles: true}));
        input.dispatchEvent(new KeyboardEvent('keyup', {bubbles: true, key: 's'}));
        let waited = 0;
        const poll = setInterval(() => {
            const n = document.querySelectorAll('.md-search-result__item').length;
            waited += 100;
            if (n > 0 || waited > 20000) { clearInterval(poll); resolve(n); }
        }, 100);
    })""")
    assert found and found > 0, f"the search box found {found} results for 'violations'"
    print(_screenshot(browser, shots / "search_violations.png"))
