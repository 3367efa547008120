"""A minimal PNG encoder (zlib + struct), so a vision planner needs no image library.

Only what the planner sends: 8-bit greyscale, RGB or RGBA, no interlacing, filter type 0
on every row. The output is deterministic for a given zlib; recording keys do not rely on
the compressed bytes (see :func:`planner.recording.request_key`).
"""

from __future__ import annotations

import base64
import struct
import zlib

import numpy as np

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# PNG colour types by number of channels.
_COLOUR_TYPE = {1: 0, 3: 2, 4: 6}


def _chunk(tag: bytes, data: bytes) -> bytes:
    crc = zlib.crc32(tag + data) & 0xFFFFFFFF
    return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", crc)


def encode_png(image: np.ndarray, *, level: int = 6) -> bytes:
    """Encode an 8-bit image as PNG bytes.

    Args:
      image: ``(H, W)``, ``(H, W, 1)``, ``(H, W, 3)`` or ``(H, W, 4)`` array of uint8.
      level: zlib compression level, 0-9.

    Returns:
      The PNG file contents.

    Raises:
      TypeError: if the image is not uint8.
      ValueError: if the shape is not one of the above or the image is empty.

    Example:
      >>> import numpy as np
      >>> png = encode_png(np.zeros((2, 3, 3), np.uint8))
      >>> png[:8] == PNG_SIGNATURE
      True
    """
    a = np.asarray(image)
    if a.dtype != np.uint8:
        raise TypeError(f"encode_png needs uint8 pixels, got {a.dtype}")
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[2] not in _COLOUR_TYPE or a.shape[0] == 0 or a.shape[1] == 0:
        raise ValueError(f"expected an (H, W[, 1|3|4]) image, got shape {np.shape(image)}")
    h, w, c = a.shape
    # Each scanline starts with its filter byte (0: none).
    rows = np.concatenate([np.zeros((h, 1), np.uint8), a.reshape(h, w * c)], axis=1)
    ihdr = struct.pack(">IIBBBBB", w, h, 8, _COLOUR_TYPE[c], 0, 0, 0)
    return (
        PNG_SIGNATURE
        + _chunk(b"IHDR", ihdr)
        + _chunk(b"IDAT", zlib.compress(np.ascontiguousarray(rows).tobytes(), level))
        + _chunk(b"IEND", b"")
    )


def png_data_url(image: np.ndarray) -> str:
    """The image as a ``data:image/png;base64,...`` URL for an ``image_url`` message part.

    Example:
      >>> import numpy as np
      >>> png_data_url(np.zeros((1, 1), np.uint8)).startswith("data:image/png;base64,")
      True
    """
    return "data:image/png;base64," + base64.b64encode(encode_png(image)).decode("ascii")
