import numpy as np
import pytest
from png_decode import decode_data_url, decode_png

from planner.png import encode_png, png_data_url


@pytest.mark.parametrize("shape", [(5, 7), (5, 7, 1), (48, 160, 3), (3, 2, 4)])
def test_png_round_trip(shape):
    image = np.random.default_rng(1).integers(0, 256, shape, dtype=np.uint8)
    decoded = decode_png(encode_png(image))
    np.testing.assert_array_equal(decoded, image.reshape(shape[0], shape[1], -1))


def test_data_url_round_trip():
    image = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    np.testing.assert_array_equal(decode_data_url(png_data_url(image)), image)


def test_png_rejects_bad_input():
    with pytest.raises(TypeError):
        encode_png(np.zeros((2, 2, 3), np.float32))
    with pytest.raises(ValueError):
        encode_png(np.zeros((2, 2, 2), np.uint8))
    with pytest.raises(ValueError):
        encode_png(np.zeros((0, 2, 3), np.uint8))
