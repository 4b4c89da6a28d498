"""Benchmark: the browser viewer's response to its timeline slider, as a client sees it.

    .venv/bin/python benchmarks/viewer_latency.py [--moves N] [--runs 10] [--iterations 1000]

Ten ES runs of 1000 iterations on the donut, each keeping its population of 100 points at every
iteration, in one ``sigmascope view`` server (in this process, on 127.0.0.1). A websocket client
(the browser's protocol, ``tests/test_viewer.py``) connects, then moves the iteration slider
``--moves`` times to random iterations; each latency is from sending the slider's update to
receiving the last run's new mean position (every run's mean, ring and population are sent
before it, in one batch). The peer is bare viser: the same ten point clouds of 100 points and
ten spheres, moved by a slider callback that sets them from arrays in memory, timed the same
way. Prints median and p95 of both, their ratio, and the server's memory: resident set size
before building the view and after the moves.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import statistics
import time

import harness
import numpy as np

CAMERA = {"type": "ViewerCameraMessage", "wxyz": [1, 0, 0, 0], "position": [0, 0, 3], "fov": 1.0, "near": 0.01,
          "far": 100.0, "image_height": 480, "image_width": 640, "look_at": [0, 0, 0], "up_direction": [0, 0, 1]}


def frames(raw: bytes) -> list[dict]:
    import msgspec
    import zstandard

    size, packed = int.from_bytes(raw[:8], "little"), int.from_bytes(raw[8:16], "little")
    body = zstandard.ZstdDecompressor().decompress(raw[16:16 + packed], max_output_size=size)
    return msgspec.msgpack.decode(body)["messages"]


def latencies(port: int, slider_label: str, last_node: str, targets: list[int]) -> list[float]:
    """Seconds from each slider update sent to ``last_node``'s new position received."""
    import msgspec
    import viser
    from websockets.asyncio.client import connect

    async def session():
        async with connect(f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"],
                           max_size=None) as socket:
            uuid = None
            while True:
                messages = frames(await socket.recv())
                for message in messages:
                    if message["type"] == "GuiSliderMessage" and message["props"]["label"] == slider_label:
                        uuid = message["uuid"]
                if any(m["type"] == "ReplayDoneMessage" for m in messages):
                    break
            await socket.send(msgspec.msgpack.encode(CAMERA))
            await asyncio.sleep(0.5)
            out = []
            for target in targets:
                began = time.perf_counter()
                await socket.send(msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": uuid,
                                                          "updates": {"value": target}}))
                done = False
                while not done:
                    for message in frames(await asyncio.wait_for(socket.recv(), 30)):
                        done = done or (message["type"] == "SetPositionMessage" and message["name"] == last_node)
                out.append(time.perf_counter() - began)
            return out

    return asyncio.run(session())


def bare_viser(records, targets):
    """The peer: the same clouds and spheres in plain viser, moved from arrays by a slider."""
    import viser

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    clouds = [server.scene.add_point_cloud(f"/cloud{i}", np.zeros((100, 3), np.float32), colors=(0, 0, 255),
                                           point_size=0.02, precision="float32") for i in range(len(records))]
    spheres = [server.scene.add_icosphere(f"/mean{i}", radius=0.02) for i in range(len(records))]
    slider = server.gui.add_slider("iteration", min=0, max=records[0].iterations - 1, step=1, initial_value=0)

    @slider.on_update
    def _(_event):
        t = int(slider.value)
        with server.atomic():
            for record, cloud, sphere in zip(records, clouds, spheres):
                cloud.points = np.column_stack([record.population[t], np.zeros(100)]).astype(np.float32)
                sphere.position = (*record.mean_trajectory[t], 0.0)

    try:
        return latencies(server.get_port(), "iteration", f"/mean{len(records) - 1}", targets)
    finally:
        server.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--moves", type=int, default=100)
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--iterations", type=int, default=1000)
    args = parser.parse_args()
    harness.start_jax(x64=True)
    import psutil

    from sigmascope import landscapes
    from sigmascope.optimizers import OpenES, run_fused
    from sigmascope.viewer.server import view_runs

    records = run_fused(OpenES(sigma=0.05, population_size=100, learning_rate=0.01), landscapes.get("donut"),
                        args.iterations, seeds=list(range(args.runs)), population_every=1)
    rng = np.random.default_rng(0)
    targets = [int(t) for t in rng.integers(0, args.iterations, args.moves)]
    process = psutil.Process()
    before = process.memory_info().rss / 2**20
    viewer = view_runs([(str(r.seed), r) for r in records], port=0)
    try:
        ours = latencies(viewer.port, "iteration", f"/donut/runs/{args.runs - 1}/mean", targets)
        after = process.memory_info().rss / 2**20
    finally:
        viewer.close()
    peer = bare_viser(records, targets)

    def summary(values):
        values = np.asarray(values) * 1e3
        return {"median_ms": float(np.median(values)), "p95_ms": float(np.percentile(values, 95)),
                "max_ms": float(values.max())}

    result = {"runs": args.runs, "iterations": args.iterations, "population": 100, "moves": args.moves,
              "sigmascope": summary(ours), "bare_viser": summary(peer),
              "median_ratio": statistics.median(ours) / statistics.median(peer),
              "rss_mib_before_view": before, "rss_mib_after_moves": after}
    print(json.dumps(result))
    print(f"slider to scene update, {args.moves} moves: sigmascope median {result['sigmascope']['median_ms']:.1f} ms, "
          f"p95 {result['sigmascope']['p95_ms']:.1f} ms (target < 100); bare viser median "
          f"{result['bare_viser']['median_ms']:.1f} ms, p95 {result['bare_viser']['p95_ms']:.1f} ms; "
          f"ratio {result['median_ratio']:.2f}x; server RSS {before:.0f} -> {after:.0f} MiB")


if __name__ == "__main__":
    main()
