"""Offscreen MP4 rendering (deltaftc.viz.video): decoded videos, fault highlight, frames vs state, no-GL errors.

GL tests (marker ``gl``) skip with the reason when no OpenGL context can be created
(MUJOCO_GL=egl needs libEGL + Mesa; osmesa needs libOSMesa).  Episodes are short (2 s,
fault at 1.5 s) and frames small (320x240 at 15 fps).
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

from deltaftc.analysis.sensor_story import sensor_channels
from deltaftc.engine.episode import run_episode
from deltaftc.errors import ConfigError, GLUnavailableError
from deltaftc.record import EpisodeResult
from deltaftc.scenario.scenario import load_scenario
from deltaftc.viz import video
from deltaftc.viz.video import gl as gl_context

W, H, FPS, DURATION = 320, 240, 15, 2.0
SETTINGS = video.RenderSettings(width=W, height=H, fps=FPS)
ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def gl() -> str:
    try:
        return video.check_gl()
    except GLUnavailableError as exc:
        pytest.skip(f"no OpenGL context for offscreen rendering: {exc}")


@pytest.fixture(scope="module")
def scenario():
    return dataclasses.replace(load_scenario(), duration=DURATION)


@pytest.fixture(scope="module")
def episode(gl, scenario) -> EpisodeResult:
    r = run_episode(scenario, scenario.controllers[0])
    assert r.status == "ok" and r.fault_time == 1.5 and r.t_detect is not None
    assert r.fault_time < r.t_detect < 1.6
    return r


@pytest.fixture(scope="module")
def videos(episode, scenario, tmp_path_factory) -> Path:
    second = dataclasses.replace(episode, controller="copy")
    out = tmp_path_factory.mktemp("render") / "videos"
    got = video.render_results({episode.controller: episode, "copy": second}, scenario, out, settings=SETTINGS)
    assert got == out
    return out


def decode(path: Path) -> tuple[list[np.ndarray], object]:
    import av

    with av.open(str(path)) as c:
        st = c.streams.video[0]
        info = SimpleNamespace(
            codec=st.codec_context.name,
            pix_fmt=st.codec_context.pix_fmt,
            width=st.width,
            height=st.height,
            rate=float(st.average_rate),
        )
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(st)]
    return frames, info


@pytest.fixture(scope="module")
def stage(episode):
    """One GL context for the render_frame calls (each new one costs ~0.6 s on llvmpipe)."""
    st = video.Stage(episode.plant, SETTINGS, episode["p_d"])
    yield st
    st.close()


@pytest.fixture(scope="module")
def seg(episode):
    """A Stage (same camera as the videos) rendering segmentation images."""
    st = video.Stage(episode.plant, SETTINGS, episode["p_d"])
    st.renderer.enable_segmentation_rendering()
    yield st
    st.close()


def slider_masks(st: video.Stage, r: EpisodeResult, k: int) -> dict[int, np.ndarray]:
    """Pixels of each faulty slider's geom at step k (segmentation render), eroded by 2 px so
    that H.264 chroma subsampling at the edges does not matter."""
    st.data.qpos[:] = r.qpos[k]
    mujoco.mj_forward(st.model, st.data)
    st.update()
    img = st.renderer.render()
    out = {}
    for c in r.faulty_channels:
        gid = mujoco.mj_name2id(st.model, mujoco.mjtObj.mjOBJ_GEOM, f"slider{c}")
        m = (img[..., 0] == gid) & (img[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM))
        for ax in (0, 1):
            for sh in (-2, 2):
                m = m & np.roll(m, sh, axis=ax)
        out[c] = m
    return out


def luma(frame: np.ndarray) -> np.ndarray:
    return frame.astype(float) @ np.array([0.299, 0.587, 0.114])


def median_rgb(frame: np.ndarray, masks: dict[int, np.ndarray]) -> np.ndarray:
    m = np.zeros(frame.shape[:2], bool)
    for x in masks.values():
        m |= x
    assert m.sum() > 30, "faulty sliders barely visible from the default camera"
    return np.median(frame[m].astype(float), axis=0)


# -- timeline and arguments (no GL) ------------------------------------------------------------
def test_frame_times_real_time_and_slowmo():
    t = video.frame_times(2.0, 15)
    assert len(t) == 30 and t[0] == 0 and np.allclose(np.diff(t), 1 / 15)
    ts = video.frame_times(2.0, 15, (0.5, 1.0, 4.0))
    assert abs(len(ts) - (2.0 + 0.5 * 3) * 15) <= 1
    d = np.diff(ts)
    assert np.all(d > 0)
    inside = (ts[:-1] >= 0.5) & (ts[1:] <= 1.0)
    after = ts[:-1] >= 1.0
    assert inside.sum() > 20 and np.allclose(d[inside], 1 / 60) and np.allclose(d[after], 1 / 15)
    assert ts[-1] < 2.0


def test_argument_checks():
    assert video.parse_size("640x480") == (640, 480)
    assert video.parse_slowmo("1.4:2:4") == (1.4, 2.0, 4.0)
    for bad in ("640", "641x480", "0x0", "axb"):
        with pytest.raises(ConfigError, match="--size"):
            video.parse_size(bad)
    for bad in ("1:2", "2:1:4", "1:2:0", "a:b:c"):
        with pytest.raises(ConfigError, match="--slowmo"):
            video.parse_slowmo(bad)


def test_simplified_polyline_within_tolerance():
    s = np.linspace(0, 2 * np.pi, 2000)
    p = np.c_[0.1 * np.cos(s), 0.07 * np.sin(2 * s), np.full_like(s, -0.42)]
    idx = video.simplify_polyline(p, 2e-4)
    assert idx[0] == 0 and idx[-1] == len(p) - 1 and len(idx) < 200
    for a, b in zip(idx[:-1], idx[1:], strict=True):  # every point near its chord
        q, ab = p[a : b + 1] - p[a], p[b] - p[a]
        u = np.clip(q @ ab / (ab @ ab), 0, 1)
        assert np.max(np.linalg.norm(q - u[:, None] * ab, axis=1)) <= 2e-4 + 1e-12


def test_invalid_mujoco_gl_value_is_a_user_error(monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "bogus")
    monkeypatch.setattr(gl_context, "_GL_OK", None)
    with pytest.raises(GLUnavailableError) as exc:
        video.check_gl()
    msg = str(exc.value)
    assert "MUJOCO_GL='bogus'" in msg and all(b in msg for b in ("egl", "osmesa", "glfw"))


# -- videos --------------------------------------------------------------------------------------
@pytest.mark.gl
def test_videos_count_size_codec(videos, episode):
    assert sorted(p.name for p in videos.iterdir()) == sorted(
        [f"{episode.controller}.mp4", "copy.mp4", "side_by_side.mp4"]
    )
    for name, (w, h) in ((f"{episode.controller}.mp4", (W, H)), ("side_by_side.mp4", (2 * W, H))):
        frames, info = decode(videos / name)
        assert abs(len(frames) - DURATION * FPS) <= 1, name
        assert (info.width, info.height) == (w, h) and frames[0].shape == (h, w, 3)
        assert info.codec == "h264" and info.pix_fmt == "yuv420p" and info.rate == FPS
    # side by side: both tiles, synchronised (the second episode is a copy of the first)
    single, _ = decode(videos / f"{episode.controller}.mp4")
    sbs, _ = decode(videos / "side_by_side.mp4")
    j = 20
    left, right = sbs[j][:, :W].astype(int), sbs[j][:, W:].astype(int)
    assert np.mean(np.abs(left - single[j].astype(int))) < 4
    robot = slice(40, H - 40), slice(40, W - 40)  # outside the overlay (controller names differ)
    assert np.mean(np.abs(left[robot] - right[robot])) < 4


@pytest.mark.gl
def test_frames_show_motion(videos, episode, stage):
    frames, _ = decode(videos / f"{episode.controller}.mp4")
    a, b = frames[3].astype(int), frames[25].astype(int)
    changed = np.max(np.abs(a - b), axis=2) > 40
    assert changed.sum() > 150  # the robot moved (and the overlay changed)
    raw0 = video.render_frame(episode, 200, stage=stage, overlay=False, decorations=False)
    raw1 = video.render_frame(episode, 1800, stage=stage, overlay=False, decorations=False)
    assert (np.max(np.abs(raw0.astype(int) - raw1.astype(int)), axis=2) > 40).sum() > 100


@pytest.mark.gl
def test_fault_highlight_only_after_fault(videos, episode, scenario, seg, stage):
    frames, _ = decode(videos / f"{episode.controller}.mp4")
    tf, td = episode.fault_time, episode.t_detect
    for j in (5, 15, 22, 23, 28):
        t = j / FPS
        k = int(round(t / episode.dt))
        rgb = median_rgb(frames[j], slider_masks(seg, episode, k))
        if t < tf:  # the model's blue
            assert rgb[2] > rgb[0] + 40, (t, rgb)
        else:  # detected: red
            assert t >= td and rgb[0] > 170 and rgb[1] < 90 and rgb[2] < 90, (t, rgb)
    # between onset and detection (not on the 15 fps grid): yellow, from the raw frame
    k = int(round((tf + 0.5 * (td - tf)) / episode.dt))
    fr = video.render_frame(episode, k, stage=stage)
    rgb = median_rgb(fr, slider_masks(seg, episode, k))
    assert rgb[0] > 200 and rgb[1] > 180 and rgb[2] < 80, rgb  # yellow, not the orange platform
    before = video.render_frame(episode, int(round((tf - 0.01) / episode.dt)), stage=stage)
    rgb = median_rgb(before, slider_masks(seg, episode, int(round((tf - 0.01) / episode.dt))))
    assert rgb[2] > rgb[0] + 40, rgb


@pytest.mark.gl
def test_frame_equals_direct_render_of_recorded_state(videos, episode, scenario, stage):
    k = 1234
    raw = video.render_frame(episode, k, stage=stage, overlay=False, decorations=False)
    # a plain mujoco.Renderer on a fresh MjData at the recorded qpos, same camera and flags
    st = video.Stage(episode.plant, SETTINGS, episode["p_d"])  # for the camera only
    cam = st.camera
    st.close()
    from deltaftc.sim.plant import load_model

    m = load_model(episode.plant)
    m.vis.global_.offwidth, m.vis.global_.offheight = W, H
    d = mujoco.MjData(m)
    d.qpos[:] = episode.qpos[k]
    mujoco.mj_forward(m, d)
    r = video.make_renderer(m, W, H)
    try:
        r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        r.update_scene(d, camera=cam)
        direct = r.render()
    finally:
        r.close()
    diff = np.abs(raw.astype(int) - direct.astype(int))
    assert np.mean(np.max(diff, axis=2) > 3) < 0.002, "plate composite differs from a direct render"
    # the encoded frame at a known time equals the full raw frame (decorations, overlay) up to H.264 loss
    frames, _ = decode(videos / f"{episode.controller}.mp4")
    j = 19
    full = video.render_frame(episode, int(round(j / FPS / episode.dt)), sc=scenario, stage=stage)
    mse = np.mean((luma(frames[j]) - luma(full)) ** 2)
    assert 10 * np.log10(255**2 / mse) > 32, mse  # luma PSNR in dB (chroma is subsampled by yuv420p)
    for jj in (j - 1, j + 1):  # the neighbouring frames differ more: the frame is the one at t = j / fps
        assert np.mean((luma(frames[jj]) - luma(full)) ** 2) > 1.5 * mse


@pytest.mark.gl
def test_obstacles_drawn(episode, stage):
    sc = SimpleNamespace(
        trajectory_info={
            "mode": "obstacles",
            "z0": -0.42,
            "obstacles": [
                {"type": "circle", "center": [-0.06, -0.02], "radius": 0.03},
                {"type": "polygon", "vertices": [[-0.01, -0.06], [0.04, -0.07], [0.05, -0.02], [0.0, -0.01]]},
            ],
        }
    )
    a = video.render_frame(episode, 100, stage=stage, overlay=False)
    b = video.render_frame(episode, 100, sc=sc, stage=stage, overlay=False)
    assert (np.max(np.abs(a.astype(int) - b.astype(int)), axis=2) > 20).sum() > 100


@pytest.mark.gl
def test_cli_render_saved_episodes(episode, tmp_path, capsys):
    from deltaftc import cli

    (tmp_path / "episodes").mkdir()
    episode.save(tmp_path / "episodes" / f"{episode.controller}.npz")
    rc = cli.main(
        [
            "render",
            "--episodes",
            str(tmp_path),
            "--size",
            "160x120",
            "--fps",
            "10",
            "--quiet",
            "--slowmo",
            "1.4:1.6:2",
            "--no-side-by-side",
        ]
    )
    assert rc == 0
    frames, info = decode(tmp_path / "videos" / f"{episode.controller}.mp4")
    assert abs(len(frames) - (DURATION + 0.2) * 10) <= 1 and (info.width, info.height) == (160, 120)
    assert "wrote" in capsys.readouterr().out
    assert cli.main(["render", "--episodes", str(tmp_path), "--camera", "nope", "--quiet"]) == 2
    assert "unknown camera 'nope'" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--size", "0x0"], "--size"),
        (["--size", "640"], "--size"),
        (["--fps", "-1"], "--fps"),
        (["--fps", "0"], "--fps"),
        (["--controllers", "nope"], "unknown controller 'nope'"),
        (["--slowmo", "1:0.5:2"], "--slowmo"),
    ],
    ids=lambda x: x if isinstance(x, str) else " ".join(x),
)
def test_cli_bad_input_exits_2_with_one_line(args, needle, tmp_path, capsys):
    """Checked before any episode runs or any GL context is made: no GL needed."""
    from deltaftc import cli

    assert cli.main(["render", "--out", str(tmp_path / "o"), "--quiet", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("deltaftc render: error: ") and needle in err, err
    assert not (tmp_path / "o").exists()


@pytest.mark.gl
def test_user_geoms_fit_the_allocation(episode, scenario):
    """geoms_needed covers what an EpisodeView lays out (path, obstacles, full trail, head)."""
    need = video.geoms_needed(episode, scenario)
    v = video.EpisodeView(episode, scenario, SETTINGS)
    try:
        assert v.shapes, "the default scenario has obstacles"
        v.render(episode.n - 2)
        st = v.stage
        used = int(st.renderer.scene.ngeom) - st.n_model
        assert 0 < used <= need
        assert v.trail_done == len(v.trail_idx) - 1 or v.trail_idx[v.trail_done + 1] > episode.n - 2
        assert st.renderer.scene.maxgeom >= st.n_model + need
    finally:
        v.close()


@pytest.mark.gl
def test_top_view_inset_shows_the_growing_trail(episode, scenario, stage):
    iw, ih = round(0.3 * W) // 2 * 2, round(0.3 * H) // 2 * 2
    m = max(3, int(6 * H / 480))
    box = slice(H - m - ih, H - m), slice(W - m - iw, W - m)

    def cyan(fr: np.ndarray) -> int:  # the trail's colour, over the dark box
        r, g, b = np.moveaxis(fr.astype(int), 2, 0)
        return int(((g > r + 60) & (b > r + 80)).sum())

    def trail_px(k: int) -> int:
        return cyan(video.render_frame(episode, k, sc=scenario, stage=stage)[box])

    a, b, c = trail_px(50), trail_px(1000), trail_px(1900)
    assert a < b < c and c - a > 20, (a, b, c)
    no_inset = video.render_frame(episode, 1000, sc=scenario, stage=stage, inset=False)[box]
    assert cyan(no_inset) < b


# -- no GL: one clear line, exit code 2 --------------------------------------------------------
def _cli_subprocess(env_changes: dict[str, str | None], episodes_dir: Path, *extra: str) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    for k, v in env_changes.items():
        if v is None:
            env.pop(k, None)
        else:
            env[k] = v
    cmd = [
        sys.executable,
        "-c",
        "import sys; from deltaftc.cli import main; sys.exit(main())",
        "render",
        "--episodes",
        str(episodes_dir),
        "--out",
        str(episodes_dir / "o"),
        "--quiet",
        *extra,
    ]
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120, cwd=ROOT)


@pytest.fixture(scope="module")
def saved_episode_dir(tmp_path_factory, scenario) -> Path:
    """A tiny saved episode (no GL needed to make it)."""
    sc = dataclasses.replace(scenario, duration=0.05)
    d = tmp_path_factory.mktemp("saved")
    (d / "episodes").mkdir()
    run_episode(sc, sc.controllers[0]).save(d / "episodes" / "x.npz")
    return d


@pytest.mark.parametrize(
    "env",
    [
        pytest.param({"MUJOCO_GL": "glfw", "DISPLAY": None, "WAYLAND_DISPLAY": None}, id="glfw-no-display"),
        pytest.param({"MUJOCO_GL": "egl", "__EGL_VENDOR_LIBRARY_FILENAMES": "/nonexistent.json"}, id="egl-no-vendor"),
    ],
)
def test_no_gl_context_exits_2_with_one_clear_message(env, saved_episode_dir):
    p = _cli_subprocess(env, saved_episode_dir)
    if p.returncode == 0:
        pytest.skip(f"{env} still gave an OpenGL context here")
    assert p.returncode == 2, p.stderr
    err = p.stderr.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert err.startswith("deltaftc render: error: no OpenGL context for offscreen rendering")
    assert all(f"{b} (" in err for b in ("egl", "osmesa", "glfw")) and "MUJOCO_GL" in err
    assert not (saved_episode_dir / "o" / "videos").exists()  # failed before writing anything


def test_default_backend_falls_back_to_osmesa(saved_episode_dir):
    """MUJOCO_GL unset: egl first; when no EGL display can be initialised, osmesa."""
    import ctypes.util

    if ctypes.util.find_library("OSMesa") is None:
        pytest.skip("libOSMesa not installed (Debian/Ubuntu package libosmesa6)")
    env = {"MUJOCO_GL": None, "__EGL_VENDOR_LIBRARY_FILENAMES": "/nonexistent.json", "PYOPENGL_PLATFORM": None}
    p = _cli_subprocess(
        env, saved_episode_dir, "--size", "64x48", "--no-side-by-side", "--out", str(saved_episode_dir / "fallback")
    )
    assert p.returncode == 0, p.stderr
    assert "MUJOCO_GL=osmesa" in p.stdout


# -- sensor faults -------------------------------------------------------------------------------
SF_DURATION = 2.3  # sensor_faults.toml cut short: the 5 mm encoder-2 bias at 2 s (the freeze at 3 s is past the end)


@pytest.fixture(scope="module")
def sf_scenario():
    sc = load_scenario(ROOT / "scenarios" / "sensor_faults.toml")
    return dataclasses.replace(sc, duration=SF_DURATION, controllers=sc.controllers[:1])


@pytest.fixture(scope="module")
def sf_episode(gl, sf_scenario) -> EpisodeResult:
    r = run_episode(sf_scenario, sf_scenario.controllers[0])
    enc2 = [e for e in r.events if e["component"] == "encoder" and e["channel"] == 2]
    assert r.status == "ok" and not r.faulty_channels and r.t_detect is None  # no actuator fault, none detected
    assert enc2 and 2.0 < enc2[0]["t"] < 2.05 and len(r.events) == 1
    return r


@pytest.fixture(scope="module")
def sf_stage(sf_episode):
    st = video.Stage(sf_episode.plant, SETTINGS, sf_episode["p_d"], keep_visible=sorted(sensor_channels(sf_episode)))
    yield st
    st.close()


def magenta(fr: np.ndarray) -> np.ndarray:
    r, g, b = np.moveaxis(fr.astype(int), 2, 0)
    return (r > 170) & (b > 140) & (g < 110) & (r - g > 90)


def green(fr: np.ndarray) -> np.ndarray:
    r, g, b = np.moveaxis(fr.astype(int), 2, 0)
    return (g > 120) & (g - r > 45) & (g - b > 45)


def actuator_colours(fr: np.ndarray) -> np.ndarray:
    """The actuator highlight: yellow (fault active) or red (detected)."""
    r, g, b = np.moveaxis(fr.astype(int), 2, 0)
    return ((r > 200) & (g > 180) & (b < 80)) | ((r > 170) & (g < 70) & (b < 70))


@pytest.mark.gl
def test_sensor_fault_marked_only_after_onset(sf_episode, sf_stage):
    r = sf_episode
    t_det = r.events[0]["t"]
    k = lambda t: int(round(t / r.dt))  # noqa: E731
    scene = {t: video.render_frame(r, k(t), stage=sf_stage, overlay=False) for t in (1.0, 1.99, 2.008, 2.1, 2.29)}
    for t, fr in scene.items():
        m, g = int(magenta(fr).sum()), int(green(fr).sum())
        if t < 2.0:  # healthy: no sensor marker
            assert m < 5 and g < 5, (t, m, g)
        elif t < t_det:  # the bias is active and not yet diagnosed: magenta box at slider 2
            assert m > 40 and g < 5, (t, m, g)
        else:  # diagnosed, the reading reconstructed: green box
            assert g > 40 and m < 5, (t, m, g)
        assert actuator_colours(fr).sum() < 5, t  # no actuator highlight: the scenario has no actuator fault
    # the box is where slider 2 is: the marker pixels surround its projected centre
    st = sf_stage
    st.data.qpos[:] = r.qpos[k(2.008)]
    mujoco.mj_forward(st.model, st.data)
    gid = mujoco.mj_name2id(st.model, mujoco.mjtObj.mjOBJ_GEOM, "slider2")
    u, v = st.project(st.data.geom_xpos[gid])[0]
    vv, uu = np.nonzero(magenta(scene[2.008]))
    assert abs(np.median(uu) - u) < 15 and abs(np.median(vv) - v) < 15, (u, v, np.median(uu), np.median(vv))
    # the slider itself keeps the model's blue (the robot is fine; the reading is wrong)
    seg = video.Stage(r.plant, SETTINGS, r["p_d"], keep_visible=[1, 2])
    try:
        seg.renderer.enable_segmentation_rendering()
        for t in (2.008, 2.29):
            masks = slider_masks(seg, dataclasses.replace(r, faulty_channels=[1, 2, 3]), k(t))
            rgb = median_rgb(scene[t], masks)
            assert rgb[2] > rgb[0] + 40, (t, rgb)
    finally:
        seg.close()


@pytest.mark.gl
def test_sensor_fault_overlay_lines(sf_episode, sf_stage):
    r = sf_episode
    v = video.EpisodeView(r, None, SETTINGS, stage=sf_stage)
    t_det = r.events[0]["t"]

    def text(t: float) -> list[str]:
        k = int(round(t / r.dt))
        st, _ = v.overlay.status_line(t, v.fault_state(t), compact=True)
        return [st, *(x[0] for x in v.overlay.sensor_lines(k, t))]

    before, active, after = text(1.9), text(2.008), text(2.2)
    for lines in (before, active, after):  # the actuator line: no fault, never "active" or "detected"
        assert lines[0] == "actuator: no fault", lines
        assert not any("FAULT ACTIVE" in x or "actuator" in x and "DETECTED" in x for x in lines), lines
    assert "encoder 2: ok" in before and "encoder 1: ok" in before
    assert "encoder 2: bias since 2.000 s, undiagnosed" in active
    assert f"encoder 2: DETECTED {t_det:.3f} s, reconstructed" in after and "encoder 1: ok" in after
    # true vs measured vs used reading: the raw reading is 5 mm off, the used one only until the diagnosis
    assert "  vs true: raw  +5.00 mm, used  +5.00 mm" in active
    raw_used = [x for x in after if x.startswith("  vs true")][0]
    assert "raw  +5.00 mm" in raw_used and float(raw_used.split("used")[1].split("mm")[0]) ** 2 < 0.05**2
    legend = [x[0] for x in v.overlay.legend_lines()]
    assert not any("actuator" in x for x in legend), legend
    assert any("encoder: undiagnosed" in x for x in legend) and any("encoder: reconstructed" in x for x in legend)
    # drawn: magenta text only once the fault is active
    full = {t: video.render_frame(r, int(round(t / r.dt)), stage=sf_stage) for t in (1.9, 2.008)}
    top = slice(0, H // 3)
    assert magenta(full[1.9][top]).sum() < 5 and magenta(full[2.008][top]).sum() > 20


@pytest.mark.gl
def test_sensor_fault_video(sf_episode, sf_scenario, tmp_path):
    """The encoded video, without the overlay (its text has the marker colours too)."""
    settings = dataclasses.replace(SETTINGS, overlay=False)
    out = video.render_results(
        {sf_episode.controller: sf_episode}, sf_scenario, tmp_path, settings=settings, side_by_side=False
    )
    frames, _ = decode(out / f"{sf_episode.controller}.mp4")
    assert abs(len(frames) - SF_DURATION * FPS) <= 1
    scene = slice(0, H), slice(0, W)
    t_det = sf_episode.events[0]["t"]
    for j, fr in enumerate(frames):
        t = j / FPS
        m, g = int(magenta(fr[scene]).sum()), int(green(fr[scene]).sum())
        if t < 2.0:
            assert m < 5 and g < 5, (t, m, g)
        elif t < t_det:  # the frame at the onset (2.0 s)
            assert m > 5 and g < 5, (t, m, g)
        elif t > t_det + 0.01:
            assert g > 5 and m < 5, (t, m, g)  # the reconstructed encoder's green outline (8-45 px at 320x240)
        assert actuator_colours(fr[scene]).sum() < 5, t
    assert any(2.0 <= j / FPS < t_det for j in range(len(frames)))
