"""sensor_msgs/Image and CameraInfo <-> numpy (grey images, K and plumb_bob D)."""


import numpy as np


#: Supported sensor_msgs/Image encodings -> (dtype, channels).
IMAGE_ENCODINGS = {'mono8': (np.uint8, 1), 'mono16': (np.uint16, 1),
                   'bgr8': (np.uint8, 3), 'rgb8': (np.uint8, 3)}


def image_to_gray(msg):
    """Return a sensor_msgs/Image as a uint8 grey image (H, W), without cv_bridge.

    Supports mono8, bgr8, rgb8 and mono16 (scaled by 1/256), honouring ``step`` padding and
    ``is_bigendian``. Raises ValueError for other encodings or inconsistent sizes.
    """
    enc = msg.encoding
    if enc not in IMAGE_ENCODINGS:
        raise ValueError(f'unsupported image encoding {enc!r}; supported: '
                         f'{", ".join(IMAGE_ENCODINGS)}')
    dtype, ch = IMAGE_ENCODINGS[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    itemsize = np.dtype(dtype).itemsize
    if h <= 0 or w <= 0:
        raise ValueError(f'image has no pixels ({w}x{h})')
    if step < w * ch * itemsize:
        raise ValueError(f'image step {step} is smaller than width * pixel size '
                         f'({w * ch * itemsize})')
    data = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    if data.size != h * step:
        raise ValueError(f'image data has {data.size} bytes, expected height * step = '
                         f'{h * step}')
    rows = data.reshape(h, step)[:, :w * ch * itemsize]
    dt = np.dtype(dtype).newbyteorder('>' if msg.is_bigendian else '<')
    img = np.ascontiguousarray(rows).view(dt).reshape(h, w, ch)
    if enc == 'mono16':
        return (img[..., 0] >> 8).astype(np.uint8)
    if ch == 1:
        return img[..., 0].copy()
    b, g, r = (img[..., 0], img[..., 1], img[..., 2]) if enc == 'bgr8' else \
        (img[..., 2], img[..., 1], img[..., 0])
    # ITU-R BT.601 luma, as cv2.cvtColor(..., COLOR_BGR2GRAY)
    return np.clip(0.114 * b + 0.587 * g + 0.299 * r + 0.5, 0, 255).astype(np.uint8)


def gray_to_image(header, img):
    """Return a mono8 sensor_msgs/Image of a uint8 (H, W) array."""
    from sensor_msgs.msg import Image
    img = np.ascontiguousarray(img)
    if img.dtype != np.uint8 or img.ndim != 2:
        raise ValueError(f'expected a uint8 (H, W) image, got {img.dtype} {img.shape}')
    msg = Image(header=header, height=img.shape[0], width=img.shape[1], encoding='mono8',
                is_bigendian=0, step=img.shape[1])
    msg.data = img.tobytes()
    return msg


def camera_info_to_kd(msg):
    """Return (K (3, 3), D (5,), (width, height)) of a sensor_msgs/CameraInfo (plumb_bob)."""
    K = np.asarray(msg.k, float).reshape(3, 3)
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0 or K[2, 2] != 1:
        raise ValueError('camera_info K is not a valid pinhole matrix (fx, fy > 0, K[2,2] = 1)')
    model = msg.distortion_model or 'plumb_bob'
    D = np.asarray(msg.d, float)
    if model not in ('plumb_bob', 'none', '') or D.size not in (0, 4, 5):
        raise ValueError(f'unsupported distortion model {model!r} with {D.size} coefficients '
                         '(plumb_bob with 4 or 5 is supported)')
    if not np.all(np.isfinite(D)):
        raise ValueError('camera_info D contains non-finite values')
    D = np.concatenate([D, np.zeros(5 - D.size)])
    if msg.width <= 0 or msg.height <= 0:
        raise ValueError('camera_info has no image size')
    return K, D, (int(msg.width), int(msg.height))


def kd_to_camera_info(header, K, D, size):
    """Return a plumb_bob sensor_msgs/CameraInfo for intrinsics K, distortion D, (w, h)."""
    from sensor_msgs.msg import CameraInfo
    K = np.asarray(K, float).reshape(3, 3)
    P = np.hstack([K, np.zeros((3, 1))])
    return CameraInfo(header=header, width=int(size[0]), height=int(size[1]),
                      distortion_model='plumb_bob', d=[float(x) for x in np.ravel(D)],
                      k=K.ravel().tolist(), r=np.eye(3).ravel().tolist(),
                      p=P.ravel().tolist())
