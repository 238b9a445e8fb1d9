"""The evaluate/render job: headless MP4 (H.264, yuv420p) and a rollout that replays
without the simulator."""

from __future__ import annotations

import subprocess

from pathlib import Path

import numpy as np

from conftest import wait_for


def test_evaluate_job_writes_video_rollout_and_projection(client, tiny_expert_dataset):
    train = client.post("/api/jobs", json={"kind": "imitate", "config": {
        "algo": "bc", "task": "hopper", "steps": 100, "log_every": 50, "checkpoint_every": 100,
        "eval_every": 0, "eval_episodes": 1, "expert_dataset": str(tiny_expert_dataset)}}).json()["id"]
    run_dir = client.get(f"/api/jobs/{train}").json()["run_dir"]
    render = client.post("/api/jobs", json={
        "kind": "evaluate", "after_id": train, "parent_id": train,
        "config": {"task": "hopper", "policy": run_dir, "episodes": 1, "render_episodes": 1,
                   "max_steps": 40, "width": 160, "height": 120, "fps": 25}})
    assert render.status_code == 201, render.text
    render = render.json()["id"]
    job = wait_for(lambda: (j := client.get(f"/api/jobs/{render}").json())["status"]
                   in ("succeeded", "failed") and j, timeout_s=240, what="render job")
    assert job["status"] == "succeeded", (job["error"], client.get(f"/api/jobs/{render}/logs").json()["text"])
    artifacts = {a["path"]: a for a in client.get(f"/api/jobs/{render}/artifacts").json()["items"]}
    assert artifacts["videos/episode_0.mp4"]["kind"] == "video"
    assert artifacts["rollouts/episode_0.npz"]["kind"] == "rollout"
    assert artifacts["rollouts/projection.npz"]["kind"] == "projection"
    export = client.get(artifacts["rollouts/episode_0.html"]["url"])
    assert export.headers["content-type"].startswith("text/html")
    # A job's page runs sandboxed, off the app's origin.
    assert export.headers["content-security-policy"] == "sandbox allow-scripts"
    assert export.headers["x-content-type-options"] == "nosniff"
    assert "__VISER_EMBED_DATA__" in export.text  # plays offline from the embedded recording

    video = client.get(artifacts["videos/episode_0.mp4"]["url"])
    assert video.headers["content-type"] == "video/mp4"
    import imageio_ffmpeg
    probe = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", "-"],
                           input=video.content, capture_output=True)
    stream = next(line for line in probe.stderr.decode().splitlines() if "Video:" in line)
    assert "h264" in stream and "yuv420p" in stream and "160x120" in stream

    from reprdice.evaluation.recording import Rollout
    render_dir = Path(job["run_dir"])
    rollout = Rollout.load(render_dir / "rollouts" / "episode_0.npz")
    assert rollout.qpos.shape == (len(rollout.actions) + 1, 6) and rollout.dt > 0
    with np.load(render_dir / "rollouts" / "projection.npz") as projection:
        assert projection["points"].shape[1] == 3
        sources = set(projection["source"].tolist())
        assert 2 in sources and 0 in sources  # policy states and the run's expert states
        assert (projection["frame"][projection["source"] == 2] >= 0).all()
    assert job["result"]["videos"][0]["frames"] >= 1


def test_go2_rollout_renders_on_the_model_it_was_recorded_on(tmp_path):
    # A user's own MJCF (here the primitive Go2 written to a file) and the "real" dynamics
    # travel with the rollout, so the video shows that robot and not the packaged one.
    from app.viewer.rendering import render_video, replay_env_options
    from reprdice import envs
    from reprdice.envs.go2 import model as go2_model
    from reprdice.policies import RandomPolicy
    from reprdice.evaluation.recording import record_rollout

    path = tmp_path / "my_go2.xml"
    path.write_text(go2_model.primitive_go2_xml())
    rollout = record_rollout(RandomPolicy(12), "go2-walk", seed=0, max_steps=5,
                             env_options={"model_path": str(path), "dynamics": "real"})
    options = replay_env_options(rollout)
    assert options == {"dynamics": "real", "model_path": str(path.resolve())}
    replayed, packaged = envs.make("go2-walk", **options), envs.make("go2-walk")
    assert replayed.unwrapped.model_xml == rollout.extras["model_xml"]
    assert packaged.unwrapped.model_xml != rollout.extras["model_xml"]
    replayed.close(), packaged.close()
    written = render_video(rollout, tmp_path / "go2.mp4", width=64, height=48, fps=25)
    assert written["frames"] >= 1 and (tmp_path / "go2.mp4").stat().st_size > 0

    hopper = record_rollout(RandomPolicy(3), "hopper", seed=0, max_steps=3)
    assert replay_env_options(hopper) == {}
