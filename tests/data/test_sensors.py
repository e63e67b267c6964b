import numpy as np
import pytest

from tsgrasp.data.dataset import pick_sensor
from tsgrasp.data.sensors import (
    NOISE_SENSORS,
    StructuredLightSensor,
    UnderwaterStereoSensor,
    WristFingersSensor,
    depth_edges,
)


def step_scene() -> np.ndarray:
    d = np.full((60, 80), 2.0, np.float32)
    d[20:40, 30:50] = 1.7  # an object in front of the table
    d[:, :4] = 0  # no return
    return d


def test_structured_light_is_clean_and_keeps_empty_pixels_empty():
    d = step_scene()
    out = StructuredLightSensor().apply(d, np.random.default_rng(0))
    assert (out[d == 0] == 0).all()
    ok = (out > 0) & (d > 0)
    assert np.abs(out[ok] - d[ok]).std() < 0.01
    assert (out[depth_edges(d, 0.02)] == 0).all()  # the projector shadow at the step


def test_underwater_is_noisier_with_flying_pixels_and_moving_dropouts():
    d = step_scene()
    s = UnderwaterStereoSensor(blobs_per_frame=8)
    a, b = s.apply(d, np.random.default_rng(1)), s.apply(d, np.random.default_rng(2))
    clean = StructuredLightSensor().apply(d, np.random.default_rng(1))
    ok = (a > 0) & (clean > 0)
    assert np.abs(a[ok] - d[ok]).mean() > np.abs(clean[ok] - d[ok]).mean()
    between = (a > 1.72) & (a < 1.98)  # depths that exist in neither surface: flying pixels
    assert between.sum() > 0
    assert ((a == 0) != (b == 0)).sum() > 0  # dropout blobs differ per frame
    assert s.noise_std(np.array([2.0])) > s.noise_std(np.array([1.0]))
    np.testing.assert_array_equal(s.warp_field(d.shape), s.warp_field(d.shape))  # the rig's warp is fixed


def test_wrist_fingers_hide_two_bottom_regions_and_nothing_else():
    d = step_scene()
    s = WristFingersSensor()
    out = s.apply(d, np.random.default_rng(0))
    hidden = s.mask(d.shape)
    assert (out[hidden] == 0).all()
    np.testing.assert_array_equal(out[~hidden], d[~hidden])  # clean: every other pixel untouched
    h, w = d.shape
    assert not hidden[: int(h * (1 - s.finger_height)) - 1].any()  # nothing above the fingertips
    assert not hidden[:, w // 2].any()  # the gap between the open fingers stays visible
    for side in (-1, 1):  # each finger reaches the bottom edge at its centre
        assert hidden[h - 1, int(w / 2 + side * (s.gap + s.finger_width) / 2 * w)]
    share = hidden.mean()
    assert 0.5 * 2 * s.finger_width * s.finger_height < share < 2 * s.finger_width * s.finger_height
    np.testing.assert_array_equal(s.apply(d, np.random.default_rng(1)), out)  # fixed to the camera


def test_wrist_fingers_rejects_fingers_that_do_not_fit():
    with pytest.raises(ValueError, match="do not fit"):
        WristFingersSensor(finger_width=0.45, gap=0.2)
    with pytest.raises(ValueError, match="finger_height"):
        WristFingersSensor(finger_height=1.5)


def test_random_sensor_draws_only_the_noisy_models():
    drawn = {type(pick_sensor("random", np.random.default_rng(i))).__name__ for i in range(60)}
    assert drawn == {"NoneType", "StructuredLightSensor", "UnderwaterStereoSensor"}
    assert set(NOISE_SENSORS) == {"structured-light", "underwater-stereo"}


def test_every_sensor_can_be_named_on_the_command_lines():
    from typing import get_args, get_type_hints

    from tsgrasp.data.dataset import DatasetConfig
    from tsgrasp.data.sensors import SENSORS, SensorName
    from tsgrasp.train.trainer import TrainConfig

    assert set(get_args(SensorName)) == {"none", *SENSORS}
    assert set(get_args(get_type_hints(DatasetConfig)["sensor"])) == {"none", "random", *SENSORS}
    trainer_names = {a for arg in get_args(get_type_hints(TrainConfig)["sensor"]) for a in get_args(arg)}
    assert trainer_names == {"none", "random", *SENSORS}
