"""The browser viewer (viser) without a browser: what the server holds, what a websocket client
receives, and the slider moved from that client; the ``sigmascope view`` command."""

import asyncio
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from sigmascope import landscapes
from sigmascope.landscapes.mujoco.dynamics import World
from sigmascope.optimizers import OpenES, run
from sigmascope.viewer import landscape_view
from sigmascope.viewer.server import view_runs


@pytest.fixture(scope="module")
def donut_runs():
    """Two seeds of ES on the donut and one on the narrowing path, populations every 10th."""
    es = OpenES(sigma=0.16, population_size=20, learning_rate=0.05)
    runs = [(f"donut{s}", run(es, landscapes.get("donut"), 60, seed=s, population_every=10)) for s in (0, 1)]
    runs.append(("path", run(es, landscapes.get("narrowing-path"), 40, seed=0, population_every=10)))
    return runs


@pytest.fixture
def viewer(donut_runs):
    started = view_runs(donut_runs, port=0)
    yield started
    started.close()


def test_the_server_listens_on_loopback_only(viewer):
    import psutil

    listening = [c.laddr for c in psutil.Process().net_connections(kind="tcp")
                 if c.status == psutil.CONN_LISTEN and c.laddr.port == viewer.port]
    assert listening and {address.ip for address in listening} == {"127.0.0.1"}
    assert viewer.url == f"http://127.0.0.1:{viewer.port}"


def test_the_scene_holds_the_surface_every_trajectory_and_the_population(viewer, donut_runs):
    nodes = viewer.server.scene._handle_from_node_name
    view = viewer.views["donut"]
    assert set(viewer.views) == {"donut", "narrowing-path"}
    assert "/donut/surface" in nodes and "/narrowing-path/surface" in nodes
    for index, (_, record) in enumerate(donut_runs[:2]):
        line = nodes[f"/donut/runs/{index}/trajectory"]
        segments = np.asarray(line.points)
        assert segments.shape == (record.iterations, 2, 3)
        np.testing.assert_allclose(segments[:, 0, :2], record.mean_trajectory[:-1], atol=1e-6)  # the mean's path
        np.testing.assert_allclose(segments[-1, 1, :2], record.final_mean, atol=1e-6)
    assert [layer.label for layer in view.layers] == ["openai-es sigma 0.16 seed 0", "openai-es sigma 0.16 seed 1"]
    assert view.layers[0].colour != view.layers[1].colour


def test_moving_the_timeline_moves_means_rings_and_populations(viewer, donut_runs):
    view = viewer.views["donut"]
    record = donut_runs[0][1]
    view.set_iteration(25)
    assert int(view.slider.value) == 25
    layer = view.layers[0]
    np.testing.assert_allclose(layer.handles["mean"].position[:2], record.mean_trajectory[25], atol=1e-9)
    cloud = np.asarray(layer.handles["population"].points)
    np.testing.assert_allclose(cloud[:, :2], record.population[2], atol=1e-6)  # kept at 0, 10, 20: 20 <= 25
    assert layer.handles["population"].visible
    ring = np.asarray(layer.handles["ring"].points)[:, 0, :2]
    np.testing.assert_allclose(np.linalg.norm(ring - record.mean_trajectory[25], axis=1), record.sigma[25], rtol=1e-5)
    both = np.median([r.fitness[25] for _, r in donut_runs[:2]])  # the configuration's median over its seeds
    assert f"| openai-es sigma 0.16 | 2 | {both:.4g} |" in view.readout.content
    assert "iteration 25 / 60" in view.readout.content
    view.slider.value = 60  # as a user's slider: the final mean
    np.testing.assert_allclose(layer.handles["mean"].position[:2], record.final_mean, atol=1e-9)


def test_hiding_a_run_and_the_heatmap_mode(viewer):
    view = viewer.views["donut"]
    layer = view.layers[1]
    layer.toggle.value = False
    assert not any(layer.handles[name].visible for name in ("line", "mean", "ring", "population"))
    assert "| openai-es sigma 0.16 | 1 |" in view.readout.content  # one seed of two shown
    view.mode.value = "heatmap"
    flat = np.asarray(viewer.server.scene._handle_from_node_name["/donut/runs/0/trajectory"].points)
    np.testing.assert_allclose(flat[..., 2], 0.01 * view.width, atol=1e-6)  # just above the flat map
    viewer.show("narrowing-path")
    assert not view.frame.visible and viewer.views["narrowing-path"].frame.visible


def test_play_advances_the_timeline_by_itself(viewer):
    view = viewer.views["donut"]
    view.set_iteration(0)
    view.speed.value = 100
    view.playing.value = True
    deadline = time.monotonic() + 5
    while view.iteration < 10 and time.monotonic() < deadline:
        time.sleep(0.05)
    view.playing.value = False
    assert view.iteration >= 10


def _frames(raw: bytes) -> list[dict]:
    """viser's server-to-client frame: 8-byte lengths of the msgpack and of its zstd, then zstd."""
    import msgspec
    import zstandard

    size, packed = int.from_bytes(raw[:8], "little"), int.from_bytes(raw[8:16], "little")
    body = zstandard.ZstdDecompressor().decompress(raw[16:16 + packed], max_output_size=size)
    return msgspec.msgpack.decode(body)["messages"]


def test_a_websocket_client_receives_the_scene_and_moves_the_slider(viewer):
    """A plain Python client, as the browser would: the initial scene, then a slider move that
    the server applies and answers with the mean's new position."""
    import msgspec
    import viser
    from websockets.asyncio.client import connect

    view = viewer.views["donut"]
    view.set_iteration(0)
    seen: set[str] = set()
    sliders: dict[str, str] = {}
    moved: list[dict] = []

    async def session():
        async with connect(f"ws://127.0.0.1:{viewer.port}", subprotocols=[f"viser-v{viser.__version__}"]) as socket:
            while True:
                messages = _frames(await asyncio.wait_for(socket.recv(), 10))
                for message in messages:
                    seen.add(message["type"])
                    if message["type"] == "GuiSliderMessage":
                        sliders.setdefault(message["props"]["label"], message["uuid"])
                if any(m["type"] == "ReplayDoneMessage" for m in messages):
                    break
            send = lambda message: socket.send(msgspec.msgpack.encode(message))  # noqa: E731
            # viser treats a client as connected (and runs callbacks for it) once it reports a camera.
            await send({"type": "ViewerCameraMessage", "wxyz": [1, 0, 0, 0], "position": [0, 0, 3], "fov": 1.0,
                        "near": 0.01, "far": 100.0, "image_height": 480, "image_width": 640,
                        "look_at": [0, 0, 0], "up_direction": [0, 0, 1]})
            await send({"type": "GuiUpdateMessage", "uuid": sliders["iteration"], "updates": {"value": 30}})
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and not moved:
                for message in _frames(await asyncio.wait_for(socket.recv(), 10)):
                    if message["type"] == "SetPositionMessage" and message["name"] == "/donut/runs/0/mean":
                        moved.append(message)

    asyncio.run(session())
    assert {"ReplayDoneMessage", "LineSegmentsMessage", "PointCloudMessage", "IcosphereMessage"} <= seen
    assert view.iteration == 30
    record = view.layers[0].record
    np.testing.assert_allclose(moved[0]["position"][:2], record.mean_trajectory[30], atol=1e-6)


@pytest.fixture
def bare_server():
    """An empty viewer server on 127.0.0.1, any free port."""
    from sigmascope.viewer.server import start

    server = start("127.0.0.1", 0)
    yield server
    server.stop()


def _upgrade(uri: str, **options) -> int:
    """The status a WebSocket upgrade to ``uri`` gets: 101 when it opens, else the refusal's."""
    import viser
    from websockets.asyncio.client import connect
    from websockets.exceptions import InvalidStatus

    async def attempt():
        try:
            async with connect(uri, subprotocols=[f"viser-v{viser.__version__}"], proxy=None, open_timeout=10,
                               **options):
                return 101
        except InvalidStatus as refused:
            return refused.response.status_code

    return asyncio.run(attempt())


def _get(port: int, host: str) -> tuple[int, bytes]:
    """GET / from the server on 127.0.0.1:``port`` with the header ``Host: host``."""
    import http.client

    connection = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    try:
        connection.putrequest("GET", "/", skip_host=True)
        connection.putheader("Host", host)
        connection.endheaders()
        response = connection.getresponse()
        return response.status, response.read(2000)
    finally:
        connection.close()


def test_a_websocket_from_another_sites_page_is_refused_and_ours_are_accepted(bare_server):
    """Cross-site WebSocket hijacking: any page the user opens may connect to 127.0.0.1, and
    the browser sends its Origin; only the viewer's own pages (and programs, which send none)
    get in."""
    port = bare_server.get_port()
    url = f"ws://127.0.0.1:{port}"
    assert _upgrade(url, origin="http://evil.example") == 403
    assert _upgrade(url, origin=f"http://evil.example:{port}") == 403
    assert _upgrade(url, origin="null") == 403  # a sandboxed page or a file
    assert _upgrade(url, origin=f"http://127.0.0.1:{port}") == 101  # the viewer's own page
    assert _upgrade(url, origin=f"http://localhost:{port}") == 101
    assert _upgrade(url) == 101  # no Origin: a program such as this test's client


def test_a_request_naming_another_host_is_refused(bare_server):
    """DNS rebinding: an attacker's name pointed at 127.0.0.1 reaches the port, but the request
    names the attacker's host, and is refused, HTTP and WebSocket alike."""
    import socket

    port = bare_server.get_port()
    status, body = _get(port, f"evil.example:{port}")
    assert status == 403 and b"not this viewer's address" in body
    assert _get(port, f"127.0.0.1:{port + 1}")[0] == 403  # another port is another site
    status, body = _get(port, f"localhost:{port}")
    assert status == 200 and b"<html" in body.lower()
    rebound = socket.create_connection(("127.0.0.1", port), timeout=10)
    assert _upgrade(f"ws://evil.example:{port}", sock=rebound, origin=f"http://evil.example:{port}") == 403
    rebound = socket.create_connection(("127.0.0.1", port), timeout=10)
    assert _upgrade(f"ws://evil.example:{port}", sock=rebound) == 403


def test_beyond_loopback_the_viewer_warns_and_requires_same_origin(bare_server, monkeypatch, capsys):
    """Listening on every interface (decided here without binding it): a warning, any Host, but
    the Origin must be the Host the request came with; on one interface, only its address."""
    from websockets.datastructures import Headers

    from sigmascope.viewer import server

    def refusal(admission, host, origin=None):
        headers = Headers(Host=host, Upgrade="websocket")
        if origin is not None:
            headers["Origin"] = origin
        return admission.refusal(headers, 8080)

    everywhere = server.Admission.of("0.0.0.0")
    assert everywhere.anywhere and not everywhere.loopback
    assert "visible to your network" in everywhere.warning(8080) and "0.0.0.0:8080" in everywhere.warning(8080)
    assert refusal(everywhere, "192.168.1.5:8080", "http://192.168.1.5:8080") is None
    assert refusal(everywhere, "myhost.lan:8080") is None
    assert refusal(everywhere, "192.168.1.5:8080", "http://evil.example") is not None
    assert refusal(everywhere, "192.168.1.5:8080", "http://localhost:8080") is not None  # not same-origin
    assert refusal(everywhere, "192.168.1.5:9090") is not None  # another port
    interface = server.Admission.of("192.0.2.7")
    assert "visible to your network" in interface.warning(8080)
    assert refusal(interface, "192.0.2.7:8080", "http://192.0.2.7:8080") is None
    assert refusal(interface, "evil.example:8080") is not None and refusal(interface, "localhost:8080") is not None
    assert server.Admission.of("127.0.0.1").warning(8080) is None
    assert server.Admission.of("::1").loopback
    assert refusal(server.Admission.of("::1"), "[::1]:8080", "http://localhost:8080") is None
    assert capsys.readouterr().err == ""  # the fixture's server, on loopback, said nothing
    monkeypatch.setattr(server.Admission, "warning", lambda self, port: f"WARNING {self.bind}:{port}")
    warned = server.start("127.0.0.1", 0)  # start prints what the admission says
    try:
        assert capsys.readouterr().err == f"WARNING 127.0.0.1:{warned.get_port()}\n"
    finally:
        warned.stop()


def test_a_busy_port_is_reported_and_the_next_free_one_used(monkeypatch, capsys):
    import socket

    from sigmascope.viewer import server

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        started = server.start("127.0.0.1", port)
        try:
            used = started.get_port()
            assert used != port
            assert f"port {port} on 127.0.0.1 is taken; the viewer uses port {used}" in capsys.readouterr().err
        finally:
            started.stop()
        monkeypatch.setattr(server, "PORTS_TRIED", 1)  # bounded: no next port to try, so an error, not a wait
        with pytest.raises(server.ViewerError, match=f"port {port} is taken on 127.0.0.1; choose another --port"):
            server.start("127.0.0.1", port)


def _an_address_of_another_machine() -> str:
    """An IPv4 address this machine cannot bind (binding sends nothing): the documentation
    ranges of RFC 5737 first, which no machine is given, then 8.8.8.8."""
    import socket

    for address in ("192.0.2.1", "198.51.100.1", "203.0.113.1", "8.8.8.8"):
        with socket.socket() as probe:
            try:
                probe.bind((address, 0))
            except OSError:
                return address
    pytest.fail("this machine can bind every address tried, even the documentation ranges")


def test_view_on_an_address_it_cannot_bind_fails_at_once(tmp_path):
    """An address that is not this machine's: viser tried the next port for ever; the command
    now says so in one line and exits 2 (the subprocess's timeout catches a hang)."""
    address = _an_address_of_another_machine()
    run(OpenES(sigma=0.1, population_size=4), landscapes.get("donut"), 2).save(tmp_path / "run")
    result = subprocess.run([sys.executable, "-m", "sigmascope", "view", str(tmp_path), "--host", address],
                            capture_output=True, text=True, timeout=90)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"sigmascope: error: cannot listen on {address}: it is not an "
                                                   "address of this machine"), result.stderr


def test_trajectories_hold_kept_means_between_iterations():
    record = run(OpenES(sigma=0.1, population_size=4), landscapes.get("donut"), 10, mean_every=5)
    path = landscape_view.trajectory(record)
    assert path.shape == (11, 2)
    np.testing.assert_array_equal(path[:5], np.repeat(record.mean[:1], 5, axis=0))
    np.testing.assert_array_equal(path[-1], record.final_mean)


def test_the_view_command_serves_until_interrupted(tmp_path, donut_runs):
    import urllib.request

    donut_runs[0][1].save(tmp_path / "run")
    process = subprocess.Popen([sys.executable, "-m", "sigmascope", "view", str(tmp_path), "--port", "0"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env={**os.environ, "COLUMNS": "200"})
    try:
        url = None
        deadline = time.monotonic() + 120
        while url is None and time.monotonic() < deadline:
            line = process.stdout.readline()
            if line.startswith("sigmascope viewer: http://127.0.0.1:"):
                url = line.split()[2]
            elif not line and process.poll() is not None:
                break
        assert url, process.stderr.read()
        with urllib.request.urlopen(url, timeout=10) as page:
            assert page.status == 200 and b"<html" in page.read(2000).lower()
        process.send_signal(signal.SIGINT)
        assert process.wait(timeout=20) == 0
        assert "stopped" in process.stdout.read()
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()


def test_the_view_command_refuses_runs_it_cannot_show(tmp_path):
    record = run(OpenES(sigma=0.1, population_size=4), landscapes.get("least-squares"), 2)
    record.save(tmp_path / "ls")
    result = subprocess.run([sys.executable, "-m", "sigmascope", "view", str(tmp_path), "--port", "0"],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert "none of these runs can be shown (least-squares)" in result.stderr and "Traceback" not in result.stderr


def test_a_mujoco_run_plays_with_perturbed_copies_beside_it():
    """The pendulum's final policy and two perturbed copies: each a robot built from the model's
    geoms, its bodies where MuJoCo put them at the scrubbed step, the copies side by side."""
    from sigmascope.viewer import mujoco_view

    task = landscapes.get("pendulum-swingup-tanh")
    record = run(OpenES(sigma=0.01, population_size=4), task, 2, seed=0)
    viewer = view_runs([("pendulum", record)], port=0, copies=2)
    try:
        view = viewer.views["pendulum-swingup-tanh"]
        assert isinstance(view, mujoco_view.MujocoView) and len(view.episodes) == 3
        nodes = viewer.server.scene._handle_from_node_name
        for copy in range(3):
            assert f"/pendulum-swingup-tanh/copy{copy}/arm/geom0" in nodes  # the rod, a capsule
        episode = task.rollout(record.final_mean, seed=0)
        view.scrubber.value = 250  # as a user scrubs
        np.testing.assert_allclose(view.bodies[0][1].position, episode["xpos"][250, 1], atol=1e-9)
        np.testing.assert_allclose(view.bodies[0][1].wxyz, episode["xquat"][250, 1], atol=1e-9)
        assert nodes["/pendulum-swingup-tanh/copy2"].position[1] == pytest.approx(2 * mujoco_view.SPACING)
        perturbed = view.thetas()
        np.testing.assert_array_equal(perturbed[0], record.final_mean)
        assert np.std(perturbed[1] - perturbed[0]) == pytest.approx(view.sigma.value, rel=0.1)
        assert not np.allclose(view.episodes[1]["xquat"], view.episodes[0]["xquat"])  # perturbed: it swings otherwise
        assert "return so far" in view.readout.content and "perturbed 2" in view.readout.content
        # the same policy in other worlds: a weaker and a stronger motor beside the nominal one
        view.differ.value = mujoco_view.WORLD
        view.factor.value = "gain"  # its default range, 0.5 to 1.5
        assert (view.low.value, view.high.value) == (0.5, 1.5) and len(view.episodes) == 3
        weak = task.rollout(record.final_mean, seed=0, world=World(gain=0.5))
        np.testing.assert_allclose(view.episodes[1]["xquat"], weak["xquat"], atol=1e-12)
        np.testing.assert_allclose(view.episodes[0]["xquat"], episode["xquat"], atol=1e-12)
        assert not np.allclose(view.episodes[2]["xquat"], episode["xquat"])
        assert "gain = 0.5" in view.readout.content and "gain = 1.5" in view.readout.content
        view.differ.value = mujoco_view.PARAMETERS
        view.copies.value = 0
        assert len(view.episodes) == 1 and "/pendulum-swingup-tanh/copy1" not in nodes
    finally:
        viewer.close()


def test_a_trpo_record_plays_in_the_mujoco_view(tmp_path):
    """A policy-gradient run is an ordinary record: TRPO's pendulum record, saved and loaded,
    plays in the MuJoCo view, the deterministic policy it kept doing what the landscape's own
    episode of that policy does."""
    from sigmascope.optimizers import RunRecord
    from sigmascope.optimizers.policy_gradient.train import train
    from sigmascope.viewer import mujoco_view

    task = landscapes.get("pendulum-swingup")
    record = RunRecord.load(train("trpo", task, 2, seed=0).save(tmp_path / "trpo"))
    assert record.optimizer["name"] == "trpo" and record.iterations == 2
    viewer = view_runs([("trpo", record)], port=0, copies=1)
    try:
        view = viewer.views["pendulum-swingup"]
        assert isinstance(view, mujoco_view.MujocoView) and len(view.episodes) == 2
        np.testing.assert_array_equal(view.thetas()[0], record.final_mean)
        episode = task.rollout(record.final_mean, seed=0)
        view.scrubber.value = 120
        np.testing.assert_allclose(view.bodies[0][1].wxyz, episode["xquat"][120, 1], atol=1e-9)
        assert "return so far" in view.readout.content
    finally:
        viewer.close()


def test_the_viewer_in_headless_chromium_draws_and_follows_the_slider(viewer, tmp_path):
    """Debian's Chromium (no network but loopback) opens the viewer: the canvas shows the
    surface and the trajectories, and typing an iteration into the slider's box moves the
    scene (the server's timeline and the picture both change)."""
    from needed_tools import CHROMIUM, ROOT, require_playwright

    require_playwright()
    from PIL import Image

    view = viewer.views["donut"]
    view.set_iteration(0)
    done = subprocess.run(["node", str(ROOT / "tests" / "browser" / "check_viewer.mjs"),
                           viewer.url, str(tmp_path), "40"],
                          capture_output=True, text=True, timeout=240, cwd=ROOT,
                          env={**os.environ, "CHROMIUM": CHROMIUM})
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    import json

    result = json.loads(done.stdout.splitlines()[-1])
    assert "error" not in result, result
    assert result["outside"] == [] and result["pageErrors"] == [], result
    before = np.asarray(Image.open(tmp_path / "before.png").convert("RGB"), dtype=float)
    after = np.asarray(Image.open(tmp_path / "after.png").convert("RGB"), dtype=float)
    background = before[-1, -1]  # a corner: the empty scene behind the surface
    rows, columns = before.shape[:2]
    middle = (slice(rows // 4, rows * 7 // 8), slice(columns * 3 // 10, columns * 2 // 3))  # clear of the GUI panel
    before, after = before[middle], after[middle]
    drawn = np.any(np.abs(before - background) > 30, axis=-1)
    assert drawn.mean() > 0.1, drawn.mean()  # not a blank canvas: the surface is there
    assert len(np.unique(before.reshape(-1, 3), axis=0)) > 1000  # and shaded, not a flat fill
    run_blue = np.all(np.abs(after - np.array([31, 119, 180])) < 40, axis=-1)  # tab10's first: seed 0's colour
    assert run_blue.sum() > 200, run_blue.sum()  # its trajectory and population are drawn
    assert view.iteration == 40  # the browser's slider reached the server
    assert np.abs(after - before).mean() > 0.5  # and the picture moved


def test_run_view_streams_the_optimization_while_it_runs(tmp_path):
    """``sigmascope run --view``: a client that connects sees the mean move iteration after
    iteration (scene updates while the run is going), then the finished runs are served on the
    same port until Ctrl-C."""
    import queue
    import threading

    import msgspec
    import viser
    from websockets.asyncio.client import connect

    process = subprocess.Popen(
        [sys.executable, "-m", "sigmascope", "run", "--landscape", "donut", "--optimizer", "es", "--sigma", "0.16",
         "--iterations", "1500", "--population-every", "50", "--view", "--view-port", "0", "--out", str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ, "COLUMNS": "200"})
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in process.stdout], daemon=True).start()

    def next_line(prefix, timeout=120):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = lines.get(timeout=1)
            except queue.Empty:
                assert process.poll() is None, process.stderr.read()
                continue
            if line.startswith(prefix):
                return line
        raise AssertionError(f"no line starting with {prefix!r}")

    positions = []
    try:
        url = next_line("sigmascope viewer: http://127.0.0.1:").split()[2]
        port = url.rsplit(":", 1)[1]

        async def watch():
            async with connect(f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"]) as socket:
                await socket.send(msgspec.msgpack.encode({
                    "type": "ViewerCameraMessage", "wxyz": [1, 0, 0, 0], "position": [0, 0, 3], "fov": 1.0,
                    "near": 0.01, "far": 100.0, "image_height": 480, "image_width": 640, "look_at": [0, 0, 0],
                    "up_direction": [0, 0, 1]}))
                try:
                    while True:
                        for message in _frames(await asyncio.wait_for(socket.recv(), 30)):
                            if message["type"] == "SetPositionMessage" and message["name"] == "/live/runs/0/mean":
                                positions.append(tuple(message["position"]))
                except Exception:  # the live server closes when the run ends
                    return

        asyncio.run(watch())
        next_line("wrote 1 run record")
        final = next_line("sigmascope viewer: http://127.0.0.1:")
        assert final.split()[2] == url  # the finished run, where the page already is
        process.send_signal(signal.SIGINT)
        assert process.wait(timeout=20) == 0
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert len(set(positions)) >= 5, positions  # the mean was seen moving during the run
