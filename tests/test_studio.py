"""The studio page (issue 11) in a real browser: `styler serve --sim` in another process,
Debian's headless Chromium driven by Playwright. Choose wave + sad, see the verdict and the
preview, perform and stop; bad input shows the server's message and queues nothing; the URL
carries the choice; an emergency stop shows the banner. `python tests/test_studio.py PNG`
takes the README's screenshot with the same setup."""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path

import pytest

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]
REPO = Path(__file__).resolve().parents[1]
WAIT = 90.0
"""s before a wait for a state gives up (a hang guard on a loaded machine, not a timing)."""
WAIT_MS = WAIT * 1000
"""Options of every server the tests start (see `Server`)."""

if not Path(CHROMIUM).exists() and not os.environ.get("CI"):
    pytest.skip(f"{CHROMIUM} is missing (apt-get install chromium); CI installs it",
                allow_module_level=True)
try:
    from playwright.sync_api import expect, sync_playwright
    from websockets.sync.client import connect
except ImportError as e:
    if os.environ.get("CI"):
        raise
    pytest.skip(f"{e.name} is not installed (pip install '.[test]')", allow_module_level=True)
expect.set_options(timeout=WAIT_MS)  # waits for a state; only a hang guard


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def get(url: str) -> tuple[int, dict]:
    try:
        with urllib.request.urlopen(url, timeout=WAIT) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())


def post(url: str, doc: dict) -> tuple[int, dict]:
    req = urllib.request.Request(url, json.dumps(doc).encode(), method="POST",
                                 headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=WAIT) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())


def wait_until(condition, what: str, proc: subprocess.Popen | None = None):
    """Poll until `condition()` is truthy (returns it); fails if `proc` exits first."""
    deadline = time.monotonic() + WAIT
    while time.monotonic() < deadline:
        with contextlib.suppress(OSError):
            if value := condition():
                return value
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"exited {proc.returncode} waiting for {what}: "
                                 f"{proc.communicate()}")
        time.sleep(0.1)
    raise AssertionError(f"no {what} within {WAIT:g} s")


class Server:
    """`styler serve --sim --http-port P` in another process (idle breathing on, as a user
    runs it), once it answers /state."""

    def __init__(self, *args: str):
        self.url = f"http://127.0.0.1:{free_port()}"
        env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "styler.cli", "serve", "--sim", "--no-prepare-ahead", *args,
             "--http-port", self.url.rsplit(":", 1)[1]], cwd=REPO, env=env, stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True)
        wait_until(lambda: get(self.url + "/state")[0] == 200, "answer to GET /state",
                   self.proc)

    def state(self) -> dict:
        return get(self.url + "/state")[1]

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.communicate(timeout=WAIT)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.communicate()


class Events:
    """A WebSocket client on /events collecting every event."""

    def __init__(self, url: str):
        self.stack = contextlib.ExitStack()
        self.ws = self.stack.enter_context(connect(url.replace("http", "ws", 1) + "/events",
                                                   open_timeout=WAIT))
        self.items: list[dict] = []
        self.cond = threading.Condition()
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        with contextlib.suppress(Exception):
            for message in self.ws:
                with self.cond:
                    self.items.append(json.loads(message))
                    self.cond.notify_all()

    def wait(self, **match) -> dict:
        deadline = time.monotonic() + WAIT
        with self.cond:
            while True:
                for e in self.items:
                    if all(e.get(k) == v for k, v in match.items()):
                        return e
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"no event {match}; got {self.items}")
                self.cond.wait(left)

    def close(self) -> None:
        self.stack.close()
        self.thread.join(timeout=10)


@pytest.fixture(scope="module")
def server():
    s = Server()
    yield s
    s.close()


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        yield b
        b.close()


class Console:
    """Errors the page logged or threw."""

    def __init__(self, page):
        self.errors: list[str] = []
        page.on("console", lambda m: m.type == "error" and self.errors.append(m.text))
        page.on("pageerror", lambda e: self.errors.append(str(e)))

    def unexpected(self, allowed: str | None = None) -> list[str]:
        return [e for e in self.errors if not (allowed and re.search(allowed, e))]


@pytest.fixture
def page(browser):
    context = browser.new_context(viewport={"width": 1366, "height": 900})
    page = context.new_page()
    page.set_default_timeout(WAIT_MS)
    page.console = Console(page)
    yield page
    context.close()


def choose(page, gesture: str, emotion: str) -> None:
    page.get_by_test_id("gesture").select_option(gesture)
    page.get_by_test_id("emotion").select_option(emotion)


def test_wave_sad_verdict_preview_perform_stop(server, page):
    page.goto(server.url + "/")
    expect(page.get_by_test_id("gesture")).to_be_visible()
    choose(page, "wave", "sad")
    verdict = page.get_by_test_id("verdict")
    expect(verdict).to_contain_text("sad wave at intensity 1")
    expect(verdict).to_contain_text(re.compile(r"Feasible|Infeasible"))
    expect(verdict).to_have_attribute("aria-busy", "false")
    check = get(server.url + "/check?gesture=wave&emotion=sad&intensity=1")[1]
    expect(verdict).to_contain_text(check["fix"]["text"])
    assert re.search(r"gesture=wave&emotion=sad&intensity=1", page.url)
    preview = page.get_by_test_id("preview")
    expect(preview).to_have_attribute("src", re.compile(r"^/preview\?gesture=wave&emotion=sad"))
    page.wait_for_function("document.querySelector('[data-testid=preview]').naturalWidth > 0")
    expect(page.get_by_test_id("plot")).to_have_attribute("src", re.compile(r"^/plot\?"))

    events = Events(server.url)
    try:
        page.get_by_test_id("perform").click()
        state = page.get_by_test_id("state")
        started = events.wait(event="started")
        expect(page.get_by_test_id("playing")).to_contain_text(f"sad wave at 1 ({started['id']})")
        expect(page.locator(f"[data-testid=events] li[data-event=started]"
                            f"[data-id='{started['id']}']")).to_have_count(1)
        assert server.state()["playing"] == started["id"]
        page.get_by_test_id("stop").click()
        events.wait(event="stopped")
        events.wait(event="cancelled", id=started["id"])
        expect(page.locator("[data-testid=events] li[data-event=stopped]")).to_have_count(1)
        expect(page.get_by_test_id("playing")).to_have_text("nothing")
        expect(state).to_have_attribute("data-queue", "")
        assert server.state()["playing"] is None and server.state()["queue"] == []
    finally:
        events.close()
    assert page.console.unexpected() == []


def test_the_url_carries_the_choice(server, page):
    spec = "angry@0.6+tired@0.4"
    page.goto(server.url + "/?" + urllib.parse.urlencode(
        {"gesture": "knock", "emotion": spec, "intensity": "0.8"}))
    expect(page.get_by_test_id("verdict")).to_contain_text(f"{spec} knock at intensity 0.8")
    expect(page.get_by_test_id("gesture")).to_have_value("knock")
    expect(page.get_by_test_id("blend")).to_have_value(spec)
    expect(page.get_by_test_id("intensity")).to_have_value("0.8")
    page.get_by_test_id("emotion").select_option("happy")  # clears the blend
    expect(page.get_by_test_id("verdict")).to_contain_text("happy knock at intensity 0.8")
    assert "emotion=happy" in page.url
    assert page.console.unexpected() == []


def test_bad_input_shows_the_server_message_and_queues_nothing(server, page):
    page.goto(server.url + "/?gesture=wave&emotion=sad&intensity=1")
    expect(page.get_by_test_id("verdict")).to_contain_text("sad wave at intensity 1")
    before = server.state()
    assert before["playing"] is None and before["queue"] == []
    events = Events(server.url)
    try:
        # a blend that does not parse
        bad = "sad@@2+"
        page.get_by_test_id("blend").fill(bad)
        message = get(server.url + "/check?" + urllib.parse.urlencode(
            {"gesture": "wave", "emotion": bad, "intensity": "1"}))
        assert message[0] == 400
        error = page.get_by_test_id("blend-error")
        expect(error).to_have_text(message[1]["error"])
        expect(page.get_by_test_id("blend")).to_have_attribute("aria-invalid", "true")
        with page.expect_response(lambda r: r.url.endswith("/perform")) as sent:
            page.get_by_test_id("perform").click()
        assert sent.value.status == 400
        status, reply = post(server.url + "/perform",
                             {"gesture": "wave", "emotion": bad, "intensity": 1})
        assert status == 400
        expect(error).to_have_text(reply["error"])

        # an intensity out of range
        page.get_by_test_id("blend").fill("")
        page.get_by_test_id("intensity").fill("5")
        error = page.get_by_test_id("intensity-error")
        expect(error).to_have_text(get(server.url + "/check?gesture=wave&emotion=sad"
                                       "&intensity=5")[1]["error"])
        with page.expect_response(lambda r: r.url.endswith("/perform")) as sent:
            page.get_by_test_id("cut-in").click()
        assert sent.value.status == 400
        status, reply = post(server.url + "/perform",
                             {"gesture": "wave", "emotion": "sad", "intensity": 5})
        assert status == 400
        expect(error).to_have_text(reply["error"])

        # a sentinel event after all of that: nothing was queued before it
        post(server.url + "/mood", {"emotion": None})
        events.wait(event="mood")
        assert [e for e in events.items if e["event"] != "mood"] == []
        expect(page.locator("[data-testid=events] li[data-event=mood]")).to_have_count(1)
        assert page.locator("[data-testid=events] li[data-event=queued]").count() == 0
        after = server.state()
        assert after["playing"] is None and after["queue"] == []
    finally:
        events.close()
    # the 400 replies are the only errors Chromium logs
    assert page.console.unexpected(r"status of 400") == []


def test_estop_shows_the_safe_state_banner(browser):
    server = Server()
    try:
        context = browser.new_context(viewport={"width": 1366, "height": 900})
        page = context.new_page()
        page.set_default_timeout(WAIT_MS)
        console = Console(page)
        page.goto(server.url + "/")
        expect(page.get_by_test_id("verdict")).to_have_attribute("aria-busy", "false")
        expect(page.locator("#banner")).to_be_hidden()
        page.get_by_test_id("estop").click()
        expect(page.locator("#banner")).to_contain_text("safe state")
        expect(page.get_by_test_id("perform-error")).to_contain_text("emergency stop")
        assert server.state()["running"] is False
        assert console.unexpected() == []
        context.close()
    finally:
        server.close()


def test_hardware_health_is_reported_per_servo():
    """GET /hardware's document from a hardware backend's last health reading."""
    from types import SimpleNamespace

    import numpy as np

    from hw.config import load_config
    from styler.runtime.backends import Feedback
    from styler.runtime.studio import _hardware

    config = load_config(None)
    n = len(config.joints)
    errors = np.zeros(n, int)
    errors[2] = 0x24  # overheating + overload
    backend = SimpleNamespace(name="hw", config=config, port="/dev/ttyFAKE")
    health = Feedback(np.zeros(n), np.full(n, 41.0), None, errors)
    state = {"running": False, "fault": "hardware alert; all servos holding position"}
    doc = _hardware(SimpleNamespace(backend=backend, health=health, state=lambda: state))
    assert doc["fault"] == state["fault"] and doc["running"] is False and doc["read"]
    third = doc["servos"][2]
    assert third["errors"] == ["overheating", "overload"] and third["temperature"] == 41.0
    assert all(s["errors"] == [] for k, s in enumerate(doc["servos"]) if k != 2)
    assert all(s["hardware_error"] is None for s in _hardware(
        SimpleNamespace(backend=backend, health=None, state=lambda: state))["servos"])
    sim = SimpleNamespace(name="sim")
    assert _hardware(SimpleNamespace(backend=sim, health=None,
                                     state=lambda: state))["servos"] is None


def screenshot(path: str) -> None:
    """The README's picture: sad wave chosen and performing, on a laptop-size viewport."""
    server = Server()
    try:
        with sync_playwright() as p:
            b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
            page = b.new_page(viewport={"width": 1366, "height": 860})
            page.set_default_timeout(WAIT_MS)
            page.goto(server.url + "/?gesture=wave&emotion=sad&intensity=1")
            post(server.url + "/mood", {"emotion": "tired", "intensity": 0.5, "ramp": 1.0})
            page.wait_for_function(
                "document.querySelector('[data-testid=preview]').naturalWidth > 0 && "
                "document.querySelector('[data-testid=plot]').naturalWidth > 0")
            page.get_by_test_id("perform").click()
            page.get_by_test_id("perform").click()
            expect(page.locator("[data-testid=events] li[data-event=started]")).to_have_count(1)
            page.get_by_test_id("intensity").focus()
            page.screenshot(path=path)
            b.close()
    finally:
        server.close()


if __name__ == "__main__":
    screenshot(sys.argv[1] if len(sys.argv) > 1 else "docs/studio.png")


def test_an_unknown_gesture_in_the_url_is_named_not_replaced_silently(server, page):
    page.goto(server.url + "/?gesture=nope&emotion=angry&intensity=1")
    message = get(server.url + "/check?gesture=nope&emotion=angry&intensity=1")
    assert message[0] == 400
    expect(page.get_by_test_id("gesture-error")).to_have_text(message[1]["error"])
    expect(page.get_by_test_id("gesture")).to_have_attribute("aria-invalid", "true")
    page.get_by_test_id("gesture").select_option("knock")  # a valid choice clears it
    expect(page.get_by_test_id("verdict")).to_contain_text("angry knock at intensity 1")
    expect(page.get_by_test_id("gesture-error")).to_have_text("")
