"""Headless Chromium driven over the DevTools protocol (its websocket, no driver): open a page, run JavaScript,
click by label, take screenshots. Used by the viewer's benchmark and its browser test."""
from __future__ import annotations

import base64
import json
import shutil
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

INSTALL_HINT = 'no Chromium found: sudo apt install chromium (make test installs it when run as root)'
# SwiftShader renders WebGL in software: a machine without a GPU (or a display) shows the scene too.
FLAGS = ('--headless=new', '--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader',
         '--no-first-run', '--no-default-browser-check', '--disable-background-timer-throttling',
         '--disable-renderer-backgrounding', '--remote-debugging-port=0')


def chromium_path() -> str | None:
    return next((p for p in map(shutil.which, ('chromium', 'chromium-browser', 'google-chrome')) if p), None)


class Browser:
    """One headless Chromium with one page; ``close`` ends it (also as a context manager)."""

    def __init__(self, width: int = 1280, height: int = 800, timeout: float = 30.0) -> None:
        from websockets.sync.client import connect

        executable = chromium_path()
        if executable is None:
            raise FileNotFoundError(INSTALL_HINT)
        self.timeout = timeout
        self.profile = Path(tempfile.mkdtemp(prefix='particle_sim_chromium_'))
        self.process = subprocess.Popen([executable, *FLAGS, f'--window-size={width},{height}',
                                         f'--user-data-dir={self.profile}', 'about:blank'],
                                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        port = self._devtools_port()
        with urllib.request.urlopen(f'http://127.0.0.1:{port}/json/list', timeout=timeout) as answer:
            page = next(t for t in json.load(answer) if t['type'] == 'page')
        self.socket = connect(page['webSocketDebuggerUrl'], max_size=None, open_timeout=timeout)
        self.next_id = 0
        self.call('Page.enable')
        self.call('Runtime.enable')

    def _devtools_port(self) -> int:
        marker = self.profile / 'DevToolsActivePort'  # Chromium writes the port it chose here
        deadline = time.monotonic() + self.timeout
        while time.monotonic() < deadline:
            if marker.exists() and marker.read_text().strip():
                return int(marker.read_text().split()[0])
            if self.process.poll() is not None:
                raise RuntimeError(f'chromium exited with {self.process.returncode} before it listened')
            time.sleep(0.05)
        self.close()
        raise TimeoutError(f'chromium did not open its DevTools port within {self.timeout:g} s')

    def call(self, method: str, **params: Any) -> dict:
        """One DevTools command, its result (events that come meanwhile are passed over)."""
        self.next_id += 1
        self.socket.send(json.dumps({'id': self.next_id, 'method': method, 'params': params}))
        deadline = time.monotonic() + self.timeout
        while True:
            reply = json.loads(self.socket.recv(timeout=max(deadline - time.monotonic(), 0.01)))
            if reply.get('id') == self.next_id:
                if 'error' in reply:
                    raise RuntimeError(f'{method}: {reply["error"].get("message")}')
                return reply['result']

    def open(self, url: str) -> None:
        self.call('Page.navigate', url=url)

    def evaluate(self, expression: str) -> Any:
        """The value of a JavaScript expression in the page (promises awaited)."""
        result = self.call('Runtime.evaluate', expression=expression, returnByValue=True, awaitPromise=True)
        if 'exceptionDetails' in result:
            details = result['exceptionDetails']
            raise RuntimeError(f'{expression[:60]}: {details.get("exception", {}).get("description") or details}')
        return result['result'].get('value')

    def wait_for(self, expression: str, timeout: float = 30.0) -> Any:
        """The first truthy value of ``expression``, polled (it may throw while the page loads); TimeoutError
        names it and the last error."""
        deadline, error = time.monotonic() + timeout, ''
        while time.monotonic() < deadline:
            try:
                value = self.evaluate(expression)
            except RuntimeError as failed:
                value, error = None, f' (last: {failed})'
            if value:
                return value
            time.sleep(0.1)
        raise TimeoutError(f'the page never gave {expression[:80]!r} within {timeout:g} s{error}')

    def click(self, text: str) -> None:
        """Click the first button whose label is ``text``; LookupError when the page has none."""
        found = self.evaluate(f"""(() => {{
            const button = [...document.querySelectorAll('button')]
                .find(b => b.textContent.trim() === {json.dumps(text)});
            if (!button || button.disabled) return false;
            button.click(); return true; }})()""")
        if not found:
            raise LookupError(f'no enabled button labelled {text!r} on the page')

    def fill(self, label: str, text: str) -> None:
        """Type ``text`` into the input labelled ``label`` (all of it replaced) and press Enter, as a person
        would; LookupError when the page has no such enabled input."""
        found = self.evaluate(f"""(() => {{
            const label = [...document.querySelectorAll('label')]
                .find(l => l.textContent.trim() === {json.dumps(label)});
            let input = label && label.htmlFor ? document.getElementById(label.htmlFor) : null;
            if (input && !['INPUT', 'TEXTAREA'].includes(input.tagName)) input = null;  // a slider's own div
            for (let e = label; !input && e; e = e.parentElement)
                input = [...e.querySelectorAll('input, textarea')].find(i => i.type !== 'hidden') || null;
            if (!input || input.disabled) return false;
            input.focus(); input.select(); return true; }})()""")
        if not found:
            raise LookupError(f'no enabled input labelled {label!r} on the page')
        self.call('Input.insertText', text=text)
        for kind in ('keyDown', 'keyUp'):
            self.call('Input.dispatchKeyEvent', type=kind, key='Enter', code='Enter', windowsVirtualKeyCode=13,
                      text='\r' if kind == 'keyDown' else '')

    def screenshot(self, path: Path | str) -> Path:
        data = self.call('Page.captureScreenshot', format='png')['data']
        Path(path).write_bytes(base64.b64decode(data))
        return Path(path)

    def close(self) -> None:
        socket = getattr(self, 'socket', None)
        if socket is not None:
            socket.close()
        self.process.terminate()
        try:
            self.process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        shutil.rmtree(self.profile, ignore_errors=True)

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
