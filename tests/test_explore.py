"""``helijax explore``: the browser app over a sweep file (issue 23).

Browser tests (``-m browser``) drive Debian's Chromium (``apt-get install chromium``) with
Playwright (``pip install playwright``; its own browser download is never used). Without
Chromium or Playwright they skip, except under CI (``CI`` set), where they must run.
The server runs as ``python -m helijax.cli explore ...`` in a subprocess, as a user runs it.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

import helijax as hj

CHROMIUM = os.environ.get("HELIJAX_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOCS_SHOT = os.environ.get("HELIJAX_EXPLORE_DOCS_SHOT")  # set: also copy the screenshot there (docs/)

try:
    import bokeh  # noqa: F401
except ImportError:
    if os.environ.get("CI"):
        raise ImportError("CI must run tests/test_explore.py: pip install -e '.[test,explore]' playwright") from None
    pytest.skip("helijax explore needs bokeh: pip install 'helijax[explore]'", allow_module_level=True)


def _browser_or_skip():
    """Playwright's sync API, or a skip (a failure under CI: there the browser tests must run)."""
    why = None
    if not os.path.exists(CHROMIUM):
        why = f"no Chromium at {CHROMIUM} (apt-get install chromium)"
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        why = why or "no Playwright (pip install playwright)"
    if why:
        if os.environ.get("CI"):
            pytest.fail(f"browser tests must run in CI: {why}")
        pytest.skip(why)
    return sync_playwright


# --- files ----------------------------------------------------------------------------


def _basin_spec(name: str = "explore_test", t: float = 60.0):
    """A 3 x 3 basin map of Table 1 over (omega_x, omega_y) with omega_z, a, b at E1: sinks (E1) and the
    hidden chaotic attractor within 60 + 60 s (Fig. 4b's starts are among its cells' neighbours)."""
    from helijax.sweeps import fig4_basin

    E1 = tuple(float(v) for v in fig4_basin.e1())
    return hj.SweepSpec(name=name, axes=(hj.Axis.of("omega_x", [-20.0, 20.0, 60.0]),
                                         hj.Axis.of("omega_y", [0.0, 35.0, 70.0])),
                        y0=E1, equilibria={"E1": E1}, k=3, dt=2e-3, t_transient=t, t_measure=t, tile_size=3,
                        # This UI test needs a chaotic and a sink cell, and one orbit's label is a sample: at
                        # 40 + 40 s the map had one or two chaotic cells, and which ones changed with the last
                        # bits (dt 2e-3 against 1.99e-3, 2.01e-3, 1.98e-3; and once in CI, after other tiers).
                        # At 60 + 60 s it has four sinks and three or four chaotic cells under all four dts
                        # (2026-12-21). The evidence is left out: at these lengths it may call chaos undetermined.
                        outputs=hj.OUTPUTS)


@pytest.fixture(scope="module")
def small_map(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("explore") / "small.h5")
    hj.run_sweep(_basin_spec(), path, progress=False)
    ds = hj.load(path)
    reg = ds.regime.values
    assert (reg == hj.Regime.CHAOTIC).any() and (reg == hj.Regime.SINK).any(), reg
    return path


# --- the server -------------------------------------------------------------------------


class Server:
    """``helijax explore FILE --port 0 --no-browser`` in a subprocess; its URL from what it prints."""

    def __init__(self, path: str, *args: str, timeout: float = 120.0):
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen([sys.executable, "-m", "helijax.cli", "explore", path, "--port", "0",
                                      "--no-browser", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, env=env, cwd=ROOT)
        self.lines: list[str] = []
        t0 = time.time()
        self.url = None
        while time.time() - t0 < timeout:
            line = self.proc.stdout.readline()
            if not line:
                raise AssertionError(f"explore exited early: {self.proc.wait()} {self.proc.stderr.read()}")
            self.lines.append(line)
            m = re.search(r"open (http://\S+)", line)
            if m:
                self.url = m.group(1)
                break
        assert self.url, self.lines
        self.port = int(re.search(r":(\d+)/", self.url).group(1))
        self.base = f"http://127.0.0.1:{self.port}"
        # The stderr pipe is drained (Bokeh logs there); a full pipe would block the server.
        self.err: list[str] = []
        threading.Thread(target=lambda: self.err.extend(self.proc.stderr), daemon=True).start()
        threading.Thread(target=lambda: self.lines.extend(self.proc.stdout), daemon=True).start()

    def stop(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


@pytest.fixture(scope="module")
def server(small_map):
    s = Server(small_map)
    yield s
    s.stop()


def _get(url: str, headers: dict | None = None) -> tuple[int, bytes]:
    req = urllib.request.Request(url, headers=headers or {})
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.read()


def _ws_status(port: int, origin: str, path: str = "/ws") -> int:
    """The HTTP status of a websocket upgrade from ``origin`` (101: accepted)."""
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall((f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
                   "Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
                   "Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: bokeh, x\r\n"
                   f"Origin: {origin}\r\n\r\n").encode())
        head = s.recv(4096).split(b"\r\n")[0].decode()
    return int(head.split()[1])


def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "helijax.cli", "explore", *args, "--no-browser"],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def _one_line_error(r: subprocess.CompletedProcess, *needles: str) -> None:
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert len(lines) == 1 and lines[0].startswith("helijax explore: error: "), r.stderr
    for n in needles:
        assert n in lines[0], lines[0]
    assert "open http" not in r.stdout  # no server was started


# --- the page ---------------------------------------------------------------------------

CELL_XY = """(cell) => {
  const plot = Bokeh.documents[0].get_model_by_name('map');
  const view = Bokeh.index.find_one(plot);
  const src = plot.renderers.find(r => r.data_source && r.data_source.data.xc).data_source;
  const r = view.canvas_view.el.getBoundingClientRect();
  return [r.x + view.frame.x_scale.compute(src.data.xc[cell]), r.y + view.frame.y_scale.compute(src.data.yc[cell]),
          src.data.xc.length]
}"""


def _open_page(browser, url: str):
    page = browser.new_page(viewport={"width": 1300, "height": 1900})
    page.goto(url)
    page.wait_for_selector(".hj-status", timeout=60_000)
    page.wait_for_function("() => window.Bokeh && Bokeh.documents.length > 0 && "
                           "Bokeh.documents[0].get_model_by_name('map') != null", timeout=60_000)
    page.wait_for_timeout(500)
    return page


def _click_cell(page, cell: int, timeout_s: float = 120) -> float:
    """Click a cell of the map; wait until its spectrum and orbit are shown; the seconds that took."""
    x, y, _ = page.evaluate(CELL_XY, cell)
    req = page.locator(".hj-req")
    n = int(req.get_attribute("data-req")) if req.count() else 0  # the page's count of clicks so far
    page.mouse.click(x, y)
    t0 = time.time()
    page.wait_for_selector(f"[data-stage=orbit][data-req='{n + 1}']", timeout=timeout_s * 1000)
    return time.time() - t0


def _pixel(img, x: float, y: float) -> tuple[int, int, int]:
    return img.getpixel((int(round(x)), int(round(y))))[:3]


def _hex(c: str) -> tuple[int, int, int]:
    return tuple(int(c[i:i + 2], 16) for i in (1, 3, 5))


@pytest.mark.browser
@pytest.mark.slow
def test_map_click_chaotic_and_sink_cells(server, small_map, tmp_path):
    """The map is drawn; a chaotic and a sink cell are clicked; the orbit panel shows the file's L1 to the
    printed digits, bit-for-bit agreement, the spectrum and the evidence; a screenshot is kept."""
    from PIL import Image

    from helijax.plot import REGIME_COLOURS

    sync_playwright = _browser_or_skip()
    ds = hj.load(small_map)
    reg = ds.regime.values
    ny = reg.shape[1]
    chaotic = [int(i * ny + j) for i, j in np.argwhere(reg == hj.Regime.CHAOTIC)][0]
    sink = [int(i * ny + j) for i, j in np.argwhere(reg == hj.Regime.SINK)][0]
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = _open_page(browser, server.url)
            # The map is drawn: 9 cells, each cell's centre in its regime's colour.
            x, y, n = page.evaluate(CELL_XY, chaotic)
            assert n == reg.size
            shot = tmp_path / "map.png"
            page.screenshot(path=str(shot))
            img = Image.open(shot).convert("RGB")
            for cell, name in ((chaotic, "chaotic"), (sink, "sink")):
                cx, cy, _ = page.evaluate(CELL_XY, cell)
                got = np.array(_pixel(img, cx, cy))
                assert np.abs(got - np.array(_hex(REGIME_COLOURS[name]))).max() <= 8, (name, got)
            for cell in (chaotic, sink):
                i, j = divmod(cell, ny)
                _click_cell(page, cell)
                l1 = float(ds.lyapunov.values[i, j, 0])
                shown = page.locator(".hj-l1").inner_text().strip()
                assert shown == f"{l1:+.6f}", (shown, l1)
                assert page.locator(".hj-l1-stored").inner_text().strip() == f"{l1:+.6f}"
                assert page.locator(".hj-flag").get_attribute("data-same") == "1", \
                    page.locator(".hj-flag").inner_text()
                want = "chaotic" if cell == chaotic else "sink"
                assert page.locator(".hj-regime").inner_text().strip() == want
                page.wait_for_selector("[data-stage=evidence][data-req='" + page.locator(".hj-req")
                                       .get_attribute("data-req") + "']", timeout=120_000)
                inputs = page.locator("input")
                assert any(inputs.nth(k).input_value().startswith("helijax point --lyapunov ")
                           for k in range(inputs.count()))
                page.wait_for_timeout(1500)  # the remaining orbit components and the final layout
                page.screenshot(path=str(tmp_path / f"explore_{want}.png"), full_page=True)
            if DOCS_SHOT:
                shutil.copy(tmp_path / "explore_chaotic.png", DOCS_SHOT)
        finally:
            browser.close()
    assert os.path.getsize(tmp_path / "explore_chaotic.png") > 50_000


GATED_WRITER = """
import os, sys, time
import helijax as hj
from helijax._sweep import _in_process

spec = hj.SweepSpec("live", axes=(hj.Axis.linspace("I_y", 0.1, 0.6, 6), hj.Axis.linspace("omega_x", -5, 5, 6)),
                    params={"I_x": 0.29}, k=2, t_transient=0.2, t_measure=0.4, n_blocks=2, tile_size=4)

def executor(runner, todo):  # the in-process executor, held after 3 tiles until the gate file appears
    for i, item in enumerate(_in_process(runner, todo)):
        yield item
        while i == 2 and not os.path.exists(sys.argv[2]):
            time.sleep(0.05)
        if i > 2:
            time.sleep(0.3)  # slow enough for the page to see the count grow

hj.run_sweep(spec, sys.argv[1], progress=False, executor=executor)
"""


@pytest.mark.browser
@pytest.mark.slow
def test_running_sweep_fills_in(tmp_path):
    """Opened on a running sweep, the page shows helijax status's progress and the finished count grows."""
    sync_playwright = _browser_or_skip()
    path, gate = str(tmp_path / "live.h5"), str(tmp_path / "gate")
    writer = subprocess.Popen([sys.executable, "-c", GATED_WRITER, path, gate], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True)
    srv = None
    try:
        t0 = time.time()
        while True:
            if os.path.exists(path) and os.path.isdir(path + ".journal"):
                from helijax._store import sweep_status

                if sweep_status(path)["tiles_done"] >= 3:
                    break
            assert writer.poll() is None, writer.stderr.read()
            assert time.time() - t0 < 240
            time.sleep(0.2)
        srv = Server(path)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            try:
                page = _open_page(browser, srv.url)
                status = page.locator(".hj-progress").inner_text()
                assert "running (pid" in status and "progress: 3/9 tiles, 12/36 points" in status, status
                first = int(page.locator(".hj-done").get_attribute("data-done"))
                assert first == 12
                open(gate, "w").close()
                seen = [first]
                t1 = time.time()
                while seen[-1] < 36 and time.time() - t1 < 120:
                    page.wait_for_timeout(300)
                    seen.append(int(page.locator(".hj-done").get_attribute("data-done")))
                assert seen[-1] == 36, seen
                assert len(set(seen)) >= 3, seen  # it grew while the page was open, not in one jump
                page.wait_for_timeout(1500)
                assert "complete" in page.locator(".hj-progress").inner_text()
                page.screenshot(path=str(tmp_path / "live.png"), full_page=True)
            finally:
                browser.close()
        assert writer.wait(timeout=120) == 0
    finally:
        if srv is not None:
            srv.stop()
        if writer.poll() is None:
            writer.kill()
            writer.wait()


@pytest.mark.browser
@pytest.mark.slow
def test_unimportable_field_shows_map_without_recomputation(small_map, tmp_path):
    """A file whose config names a field that cannot be imported: the map, and the reason, on the page."""
    import h5py

    sync_playwright = _browser_or_skip()
    path = str(tmp_path / "other_field.h5")
    shutil.copy(small_map, path)
    with h5py.File(path, "r+") as f:
        cfg = json.loads(f.attrs["config_json"])
        cfg["model"] = "no_such_package.models:lorenz"
        f.attrs["config_json"] = json.dumps(cfg, sort_keys=True)
    srv = Server(path)
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            try:
                page = _open_page(browser, srv.url)
                note = page.locator(".hj-norecompute").first.inner_text()
                assert "no_such_package.models:lorenz" in note and "cannot be imported" in note, note
                x, y, n = page.evaluate(CELL_XY, 0)
                assert n == 9
                page.mouse.click(x, y)
                page.wait_for_selector(".hj-cell .hj-norecompute", timeout=30_000)
            finally:
                browser.close()
    finally:
        srv.stop()


# --- security ----------------------------------------------------------------------------


@pytest.mark.slow
def test_other_origin_refused(server):
    assert _ws_status(server.port, "http://evil.example") == 403
    assert _ws_status(server.port, f"http://127.0.0.1:{server.port + 1}") == 403
    assert _ws_status(server.port, f"http://localhost:{server.port}") == 101  # the served address itself


@pytest.mark.slow
def test_no_request_reads_another_file(server, small_map, tmp_path):
    secret = os.path.join(os.path.dirname(small_map), "secret.txt")
    with open(secret, "w") as f:
        f.write("SECRET-CONTENT-42")
    targets = ["/etc/passwd", secret, small_map, os.path.abspath(__file__)]
    probes = []
    for t in targets:
        rel = os.path.relpath(t, "/")
        probes += [f"/static/../../../../../../{rel}", f"/static/%2e%2e/%2e%2e/%2e%2e/%2e%2e/%2e%2e/{rel}",
                   f"/static/..%2f..%2f..%2f..%2f..%2f..%2f{rel}", f"/static/extensions/../../../../../../{rel}",
                   f"/static/extensions/%2e%2e%2f%2e%2e%2f%2e%2e%2f%2e%2e%2f{rel}", f"/{rel}", f"//{rel}",
                   f"/?file={t}", f"/ws?file={t}", f"/metadata?file={t}", f"/autoload.js?file={t}",
                   f"/static/{t}", f"/static/js/../../../../../../../{rel}"]
    with open(small_map, "rb") as f:
        h5 = f.read(4096)
    for probe in probes:
        status, body = _get(server.base + probe)
        assert b"root:x:0:0" not in body and b"SECRET-CONTENT-42" not in body, probe
        assert h5[:512] not in body and b"\x89HDF" not in body, probe
        assert b"import helijax as hj" not in body, probe
        if not probe.startswith(("/?", "/ws", "/metadata", "/autoload")):
            assert status in (400, 403, 404, 405), (probe, status)


def test_non_local_host_without_token_refused():
    r = _cli("no_such_file.h5", "--host", "0.0.0.0", timeout=60)
    _one_line_error(r, "--host 0.0.0.0", "--token")


@pytest.mark.slow
def test_token_required_when_given(small_map):
    token = "t0k3n-for-the-test-only"
    srv = Server(small_map, "--token", token)
    try:
        assert f"?token={token}" in srv.url
        status, body = _get(srv.base + "/")
        assert status == 403 and b"Bokeh" not in body and b"helijax" not in body
        assert _get(srv.base + "/?token=wrong-token-of-some-length")[0] == 403
        status, body = _get(srv.base + f"/?token={token}")
        assert status == 200 and b"Bokeh" in body
        assert _ws_status(srv.port, f"http://localhost:{srv.port}") == 403  # no token, no websocket
    finally:
        srv.stop()


# --- bad input ---------------------------------------------------------------------------


@pytest.mark.slow
def test_bad_input_one_line_errors(tmp_path):
    text = tmp_path / "notes.h5"
    text.write_text("not an HDF5 file\n")
    _one_line_error(_cli(str(text)), "not an HDF5 file")
    _one_line_error(_cli(str(tmp_path / "missing.h5")), "no such file")
    import h5py

    plain = tmp_path / "plain.h5"
    with h5py.File(plain, "w") as f:
        f["x"] = np.arange(3)
    _one_line_error(_cli(str(plain)), "not a helijax sweep file")
    _one_line_error(_cli(str(text), "--token", "short"), "--token")


def test_runs_file_has_no_map(tmp_path):
    from helijax._store import write_runs

    path = tmp_path / "runs.h5"
    write_runs(path, runs=["a"], time=np.linspace(0, 1, 5), components=["omega_x"], units={"omega_x": "rad/s"},
               data=np.zeros((1, 5, 1)), config={"name": "r"}, config_text="{}", attrs={})
    _one_line_error(_cli(str(path)), "runs file", "not a map")


@pytest.mark.slow
def test_port_in_use(small_map):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        r = subprocess.run([sys.executable, "-m", "helijax.cli", "explore", small_map, "--port", str(port),
                            "--no-browser"], capture_output=True, text=True, timeout=120, cwd=ROOT)
    _one_line_error(r, f"port {port} is in use")


# --- recomputation, without a browser -------------------------------------------------------


@pytest.mark.slow
def test_every_cell_recomputes_bit_for_bit(small_map):
    from helijax._explore.data import MapFile
    from helijax._explore.recompute import Recomputer

    f = MapFile(small_map)
    rc = Recomputer(f)
    assert rc.available, rc.reason
    for lane in range(f.n_lanes):
        res = rc.cell(lane, orbit=False, evidence=False)
        bad = [r["name"] for r in res["agreement"] if not r["same"]]
        assert not bad, (lane, bad)
        assert {r["name"] for r in res["agreement"]} >= {"lyapunov", "regime", "final_state", "omega_growth"}
    for bad in (-1, f.n_lanes, 1.5, "0", True, None):
        with pytest.raises(ValueError):
            rc.cell(bad)
    with pytest.raises(ValueError):
        f.cell_index(f.n_cells(), {})
    with pytest.raises(ValueError):
        f.choice("lyapunov; import os")


@pytest.mark.slow
def test_point_command_runs(small_map):
    """The command line shown for a cell is a valid ``helijax point`` call for that cell's parameters."""
    from helijax._explore.data import MapFile
    from helijax._explore.recompute import Recomputer, point_command

    f = MapFile(small_map)
    cmd = point_command(Recomputer(f).spec, 4)
    assert cmd.startswith("helijax point --lyapunov ")
    args = cmd.split()[2:]
    assert "--y0" in args and args[args.index("--y0") + 1] == repr(float(f.ds.omega_x.values[1]))
    from helijax.cli import build_parser

    ns = build_parser().parse_args(["point", *args])
    spec = _basin_spec()
    assert ns.t_measure == spec.t_measure and ns.n_exponents == spec.k  # the file's settings, not the CLI's defaults


def _fig6c_quick(tmp_path_factory) -> str:
    from helijax.sweeps import fig6c_inertia_map

    path = str(tmp_path_factory.mktemp("fig6c") / "fig6c_quick.h5")
    hj.run_sweep(fig6c_inertia_map.build(20), path, progress=False)  # helijax reproduce --quick's resolution
    return path


@pytest.mark.browser
@pytest.mark.slow
def test_clicks_on_every_regime_of_the_quick_fig6c_map_show_their_orbits(tmp_path_factory, tmp_path):
    """A click on a cell of every regime of the quick Fig. 6c map shows its orbit, spectrum and evidence.

    The click-to-orbit time is recorded (latency.json), not asserted: a speed goal is a benchmark's, and a
    shared machine's load would make it flaky (measured: a 3.8-4.5 s median on 2 quiet cores, docs/explore.md)."""
    sync_playwright = _browser_or_skip()
    path = _fig6c_quick(tmp_path_factory)
    ds = hj.load(path)
    reg, dt = ds.regime.values, ds.dt.values
    ny = reg.shape[1]
    cells = []
    for code in (hj.Regime.CHAOTIC, hj.Regime.SINK, hj.Regime.PERIODIC, hj.Regime.QUASI_PERIODIC,
                 hj.Regime.UNBOUNDED):
        ij = [(i, j) for i, j in np.argwhere(reg == code) if dt[i, j] == 2e-3]
        cells += [int(i * ny + j) for i, j in ij[:2]]
    srv = Server(path)
    times = {}
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            try:
                page = _open_page(browser, srv.url)
                page.wait_for_timeout(20_000)  # the server compiles the kernels in the background meanwhile
                for cell in cells:
                    times[cell] = _click_cell(page, cell)
                    page.wait_for_selector("[data-stage=evidence][data-req='" + page.locator(".hj-req")
                                           .get_attribute("data-req") + "']", timeout=120_000)
            finally:
                browser.close()
    finally:
        srv.stop()
    (tmp_path / "latency.json").write_text(json.dumps({str(k): v for k, v in times.items()}, indent=1))
    print("click to orbit and spectrum shown, s:", {k: round(v, 2) for k, v in times.items()})
    assert len(cells) >= 6 and sorted(times) == sorted(cells)
    assert all(np.isfinite(v) and v > 0 for v in times.values()), times
