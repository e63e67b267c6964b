import numpy as np

from tsgrasp.data.sensors import StructuredLightSensor, UnderwaterStereoSensor, depth_edges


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
