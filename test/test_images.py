"""Image and CameraInfo conversions without cv_bridge."""

import cv2
import numpy as np
import pytest
from sensor_msgs.msg import Image
from std_msgs.msg import Header

from active_sfm_lines.ros import msgs


def _img(enc, arr, step_pad=0, big=False):
    h, w = arr.shape[:2]
    raw = arr.astype(arr.dtype.newbyteorder('>' if big else '<')).reshape(h, -1).view(np.uint8)
    raw = np.hstack([raw, np.zeros((h, step_pad), np.uint8)])
    m = Image(height=h, width=w, encoding=enc, is_bigendian=int(big), step=raw.shape[1])
    m.data = raw.tobytes()
    return m


def test_encodings_to_gray():
    rng = np.random.default_rng(0)
    bgr = rng.integers(0, 256, (7, 9, 3), dtype=np.uint8)
    ref = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY).astype(int)
    assert np.abs(msgs.image_to_gray(_img('bgr8', bgr)).astype(int) - ref).max() <= 1
    assert np.abs(msgs.image_to_gray(_img('rgb8', bgr[..., ::-1].copy(), step_pad=5))
                  .astype(int) - ref).max() <= 1
    g = bgr[..., 0]
    assert np.array_equal(msgs.image_to_gray(_img('mono8', g, step_pad=3)), g)
    g16 = g.astype(np.uint16) * 256 + 7
    assert np.array_equal(msgs.image_to_gray(_img('mono16', g16, big=True)), g)
    assert np.array_equal(msgs.image_to_gray(_img('mono16', g16)), g)
    back = msgs.image_to_gray(msgs.gray_to_image(Header(), g))
    assert np.array_equal(back, g)


def test_bad_images_raise():
    g = np.zeros((4, 5), np.uint8)
    m = _img('mono8', g)
    m.encoding = 'yuv422'
    with pytest.raises(ValueError, match='unsupported image encoding'):
        msgs.image_to_gray(m)
    m = _img('mono8', g)
    m.data = bytes(m.data)[:-1]
    with pytest.raises(ValueError, match='bytes'):
        msgs.image_to_gray(m)
    m = _img('bgr8', np.zeros((4, 5, 3), np.uint8))
    m.step = 5
    with pytest.raises(ValueError, match='step'):
        msgs.image_to_gray(m)


def test_camera_info_round_trip_and_errors():
    K = np.array([[600.0, 0, 320], [0, 610, 240], [0, 0, 1]])
    D = [0.1, -0.05, 0.001, 0.002, 0.0]
    ci = msgs.kd_to_camera_info(Header(), K, D, (640, 480))
    K2, D2, size = msgs.camera_info_to_kd(ci)
    assert np.allclose(K2, K) and np.allclose(D2, D) and size == (640, 480)
    ci.distortion_model = 'rational_polynomial'
    with pytest.raises(ValueError, match='distortion model'):
        msgs.camera_info_to_kd(ci)
    ci = msgs.kd_to_camera_info(Header(), np.zeros((3, 3)), D, (640, 480))
    with pytest.raises(ValueError, match='pinhole'):
        msgs.camera_info_to_kd(ci)
