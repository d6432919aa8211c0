"""The tactile hand scene (ch. 5, spec §5): the MJCF compiles for every object with 57
touch sensors laid out as the electrode grid, a centred top grasp lifts and holds the
object with the wrist F/T reading its weight, a grasp beside the object touches nothing,
gripper-frame adjustments compose, and the electrode signal model has the spec's rate,
time constant and gain."""

import mujoco
import numpy as np
import pytest

from perceptjax.envs import tactile as env
from perceptjax.learning import sthmp


@pytest.fixture(scope="module")
def cylinder():
    return env.GraspSimulator("cylinder", env.HandConfig(grip_torque=1.0, shake_repeats=1))


@pytest.mark.parametrize("name", sorted(env.OBJECTS))
def test_scene_compiles_with_the_sensors(name):
    m = mujoco.MjModel.from_xml_string(env.scene_xml(name))
    touch = [i for i in range(m.nsensor) if m.sensor_type[i] == mujoco.mjtSensor.mjSENS_TOUCH]
    assert len(touch) == 3 * 19
    assert m.opt.timestep == pytest.approx(0.002)
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC


def test_electrode_cells_match_the_tactile_image():
    """The taxel placed at cell (r, c) is the electrode the image puts at (r, c)."""
    electrodes = np.zeros((3, 19))
    electrodes[0] = np.arange(1, 20)
    img = np.asarray(sthmp.tactile_image(electrodes))
    for k, (r, c) in enumerate(env.ELECTRODE_CELLS):
        assert img[r, c] == k + 1
    assert len({tuple(rc) for rc in env.ELECTRODE_CELLS}) == 19


def test_centred_grasp_lifts_and_holds(cylinder):
    p, r = env.nominal_grasp("cylinder")
    batch = cylinder.grasp(np.zeros((1, 3)), p[None], r[None])
    assert batch.touched.all()
    assert batch.touch.shape == (1, 650, 3, 19)
    assert (batch.touch[0, -1].sum(-1) > 0.3).all()  # all three fingers press
    shaken = cylinder.shake(batch)
    assert shaken.held.all() and shaken.privileged.all()
    # the wrist carries the object's weight
    np.testing.assert_allclose(shaken.force_rise, 0.35 * 9.81, rtol=0.05)


def test_grasp_beside_the_object_touches_nothing(cylinder):
    p, r = env.nominal_grasp("cylinder")
    p = p + np.array([0.2, 0.0, 0.0])
    batch = cylinder.grasp(np.zeros((1, 3)), p[None], r[None])
    assert not batch.touched.any()
    assert not cylinder.shake(batch).held.any()


def test_adjustment_in_the_gripper_frame():
    p, r = env.nominal_grasp("box", yaw=0.3)
    p2, r2 = env.adjust_pose(p, r, np.zeros(6))
    np.testing.assert_allclose(p2, p)
    np.testing.assert_allclose(r2, r)
    # +z of the gripper is the approach axis: down for a top grasp
    p3, _ = env.adjust_pose(p, r, np.array([0, 0, 0.01, 0, 0, 0]))
    np.testing.assert_allclose(p3 - p, [0, 0, -0.01], atol=1e-12)
    # a yaw adjustment turns about the approach axis and keeps it
    _, r4 = env.adjust_pose(p, r, np.array([0, 0, 0, 0, 0, 0.5]))
    np.testing.assert_allclose(r4[:, 2], r[:, 2], atol=1e-12)
    with pytest.raises(ValueError, match="delta"):
        env.adjust_pose(p, r, np.zeros(5))


def test_electrode_frames_rate_lowpass_and_gain():
    rng = np.random.default_rng(0)
    touch = np.zeros((2, 650, 3, 19))
    touch[:, 325:] = 1.0  # a step at the window's centre
    frames = env.electrode_frames(touch, rng, 0.002, env.TactileSensor(noise=0.0))
    assert frames.shape == (2, 130, 3, 19)
    gains = frames[:, -1, :, 0]
    assert ((gains > 0.9) & (gains < 1.1)).all()
    # one time constant (20 ms = 2 frames) after the step: 1 − e⁻¹ of the gain
    k = 65 + 2 - 1
    np.testing.assert_allclose(frames[:, k, :, 0], gains * (1 - np.exp(-1)), rtol=1e-6)
    noisy = env.electrode_frames(np.zeros((4, 650, 3, 19)), rng, 0.002)
    assert abs(noisy.std() - 0.02) < 0.002
    with pytest.raises(ValueError, match="touch"):
        env.electrode_frames(np.zeros((2, 650, 19)), rng, 0.002)


def test_bad_object_name():
    with pytest.raises(ValueError, match="object_name"):
        env.scene_xml("teapot")
    with pytest.raises(ValueError, match="object_name"):
        env.GraspSimulator("teapot")
