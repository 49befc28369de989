"""side_by_side: the overview | onboard picture, on small synthetic images with known answers."""

import numpy as np
import pytest

from morphgym.rendering import side_by_side


def _image(h: int, w: int, start: int = 0) -> np.ndarray:
    """An (h, w, 3) uint8 image whose pixels are all different (for small sizes)."""
    return (np.arange(h * w * 3) + start).reshape(h, w, 3).astype(np.uint8)


def test_the_onboard_image_is_scaled_to_the_overview_height():
    """A 2×2 onboard image beside a 4×6 overview becomes a 4×4 block of 2×2 pixel squares."""
    overview, onboard = _image(4, 6), _image(2, 2, start=100)
    out = side_by_side(overview, onboard)
    assert out.shape == (4, 10, 3)
    np.testing.assert_array_equal(out[:, :6], overview)
    np.testing.assert_array_equal(out[:, 6:], np.kron(onboard, np.ones((2, 2, 1), np.uint8)))
    np.testing.assert_array_equal(out[2:, 8:], np.broadcast_to(onboard[1, 1], (2, 2, 3)))


def test_pad_fills_the_rows_below_the_onboard_block_with_black():
    """A 64² onboard image beside a 480-high overview is scaled 7× and fills 448 rows; 32 stay black."""
    overview = np.full((480, 640, 3), 200, np.uint8)
    onboard = _image(64, 64)
    out = side_by_side(overview, onboard)
    assert out.shape == (480, 640 + 448, 3)
    np.testing.assert_array_equal(out[:448, 640:], onboard.repeat(7, 0).repeat(7, 1))
    assert not out[448:, 640:].any()
    np.testing.assert_array_equal(out[:, :640], overview)


def test_pad_cuts_an_onboard_image_taller_than_the_overview():
    """A 3-high onboard image beside a 2-high overview keeps its size and loses its bottom row."""
    overview, onboard = _image(2, 3), _image(3, 3, start=50)
    out = side_by_side(overview, onboard)
    assert out.shape == (2, 6, 3)
    np.testing.assert_array_equal(out[:, 3:], onboard[:2])


def test_crop_cuts_the_overview_to_the_onboard_block():
    """With fit="crop", a 2×2 onboard image beside a 5×6 overview gives 4 rows: the overview's top 4."""
    overview, onboard = _image(5, 6), _image(2, 2, start=100)
    out = side_by_side(overview, onboard, fit="crop")
    assert out.shape == (4, 10, 3)
    np.testing.assert_array_equal(out[:, :6], overview[:4])
    np.testing.assert_array_equal(out[:, 6:], onboard.repeat(2, 0).repeat(2, 1))


def test_an_unknown_fit_is_refused():
    """fit must be "pad" or "crop"; the error names the choices."""
    with pytest.raises(ValueError, match=r"'stretch' is not one of \['pad', 'crop'\]"):
        side_by_side(_image(4, 6), _image(2, 2), fit="stretch")  # type: ignore[arg-type]
