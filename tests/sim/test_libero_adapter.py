"""LIBERO backend: the pure observation adapter (always runs) and one real rollout (needs the extra)."""

from __future__ import annotations

import importlib.util
import sys

import numpy as np
import pytest
from _helpers import invoke
from scipy.spatial.transform import Rotation

from hsr_curate.errors import HsrError
from hsr_curate.sim.libero import CAMERAS, STATE_KEY, adapt_observation, quat_to_axis_angle

HAS_LIBERO = importlib.util.find_spec("libero") is not None


def _raw(rng: np.random.Generator, quat: np.ndarray, size: int = 8) -> dict[str, np.ndarray]:
    raw = {
        "robot0_eef_pos": rng.normal(size=3),
        "robot0_eef_quat": quat,
        "robot0_gripper_qpos": np.array([0.02, -0.02]),
    }
    for cam in CAMERAS:
        raw[cam] = rng.integers(0, 256, (size, size + 2, 3), dtype=np.uint8)  # non-square: catch H/W mixups
    return raw


def test_quat_to_axis_angle_matches_scipy():
    for q in Rotation.random(50, random_state=1).as_quat():  # scipy: (x, y, z, w), like robosuite
        for quat in (q, -q):  # both signs, so the w < 0 branch (angle > pi) is covered
            rv = quat_to_axis_angle(quat)
            assert Rotation.from_rotvec(rv).approx_equal(Rotation.from_quat(quat), atol=1e-9)
            angle = np.linalg.norm(rv)
            assert 0.0 <= angle <= 2 * np.pi + 1e-9
            if quat[3] >= 0:  # the datasets' convention agrees with scipy's minimal rotvec here
                np.testing.assert_allclose(rv, Rotation.from_quat(quat).as_rotvec(), atol=1e-9)
    np.testing.assert_array_equal(quat_to_axis_angle(np.array([0.0, 0, 0, 1])), np.zeros(3))
    rv = quat_to_axis_angle(np.array([1.0, 0, 0, 0]))  # 180 deg about x: LIBERO's gripper-down pose
    np.testing.assert_allclose(rv, [np.pi, 0, 0], atol=1e-12)
    with pytest.raises(ValueError, match="quaternion"):
        quat_to_axis_angle(np.zeros(3))


def test_adapt_observation_layout_and_flip():
    rng = np.random.default_rng(0)
    raw = _raw(rng, np.array([1.0, 0, 0, 0]))
    obs = adapt_observation(raw)
    assert set(obs) == {STATE_KEY, "observation.images.image", "observation.images.wrist_image"}
    s = obs[STATE_KEY]
    assert s.shape == (8,) and s.dtype == np.float32
    np.testing.assert_allclose(s[:3], raw["robot0_eef_pos"], rtol=1e-6)
    np.testing.assert_allclose(s[3:6], [np.pi, 0, 0], rtol=1e-6)
    np.testing.assert_allclose(s[6:], [0.02, -0.02], rtol=1e-6)
    for cam, key in CAMERAS.items():
        img = obs[key]
        assert img.dtype == np.uint8 and img.shape == raw[cam].shape and img.flags.c_contiguous
        np.testing.assert_array_equal(img, np.rot90(raw[cam], 2))  # 180 degree rotation
        np.testing.assert_array_equal(img[0, 0], raw[cam][-1, -1])
    unflipped = adapt_observation(raw, flip=False)
    np.testing.assert_array_equal(unflipped["observation.images.image"], raw["agentview_image"])


def test_adapt_observation_missing_key():
    raw = _raw(np.random.default_rng(0), np.array([0.0, 0, 0, 1]))
    del raw["robot0_eye_in_hand_image"]
    with pytest.raises(HsrError, match="robot0_eye_in_hand_image"):
        adapt_observation(raw)


def test_cli_without_extra_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "libero", None)  # import libero -> ImportError, installed or not
    r = invoke("sim", "eval", "--policy", "noop", "--suite", "libero_10", "--episodes", "1")
    assert r.exit_code == 2 and "pip install -e .[libero]" in r.stderr
    r = invoke("sim", "eval", "--policy", "expert", "--suite", "libero_10")
    assert r.exit_code == 2 and "expert" in r.stderr


@pytest.mark.slow
@pytest.mark.skipif(not HAS_LIBERO, reason="needs the 'libero' extra (pip install -e .[libero])")
def test_real_libero_noop_episode():
    """One short LIBERO-10 rollout: the scene builds, obs adapt, the goal check runs (noop fails)."""
    from hsr_curate.sim.libero import evaluate_libero, libero_tasks
    from hsr_curate.sim.policy import NoopPolicy

    seen: list[dict[str, np.ndarray]] = []

    class Recording(NoopPolicy):
        def act(self, obs, instruction):
            seen.append(obs)
            return super().act(obs, instruction)

    _, (task,) = libero_tasks("libero_10", ["0"])
    r = evaluate_libero(Recording(), "libero_10", ["0"], episodes=1, seeds=(0,), image_size=64, max_steps=5)
    (res,) = r.results
    assert res.task == task.name and res.instruction == task.instruction and "basket" in res.instruction
    assert res.successes == 0 and res.mean_steps == 5 and len(seen) == 5
    assert seen[0][STATE_KEY].shape == (8,) and seen[0]["observation.images.image"].shape == (64, 64, 3)
    assert seen[0]["observation.images.image"].std() > 5  # a rendered scene, not a blank frame
