"""The speed-ups of one execution change no result: each faster form is checked against
the form it replaced (kept here as the reference), on hostile inputs as well as typical
ones."""

from __future__ import annotations

import cv2
import numpy as np
from hypothesis import given, settings as hsettings, strategies as st
from hypothesis.extra.numpy import arrays

from grc.backends.sim.camera import split_noise
from grc.core.perception.segmentation import _flat_pixels, _median_u8


@given(arrays(np.float64, st.integers(1, 300), elements=st.integers(-1000, 1000).map(float)))
def test_split_noise_is_the_saturating_clip(bank):
    up, down = split_noise(bank)
    assert up.dtype == down.dtype == np.uint8
    np.testing.assert_array_equal(up, np.clip(bank, 0, 255).astype(np.uint8))
    np.testing.assert_array_equal(down, np.clip(-bank, 0, 255).astype(np.uint8))


def test_split_noise_of_a_seeded_bank_matches_the_clip():
    bank = np.rint(np.random.default_rng(3).normal(0.0, 90.0, size=60_000))  # saturates both ways
    up, down = split_noise(bank)
    np.testing.assert_array_equal(up, np.clip(bank, 0, 255).astype(np.uint8))
    np.testing.assert_array_equal(down, np.clip(-bank, 0, 255).astype(np.uint8))


@given(arrays(np.uint8, st.tuples(st.integers(1, 9), st.integers(1, 9)), elements=st.integers(0, 255)))
def test_histogram_median_is_numpys(values):
    assert _median_u8(values) == float(np.median(values))


def _flat_pixels_reference(image):
    spread = cv2.morphologyEx(image, cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)).max(axis=2)
    return spread <= 3 * float(np.median(spread)) + 1


@hsettings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 40), st.integers(2, 40), st.sampled_from([0, 2, 8, 60]))
def test_flat_pixels_are_the_reference(seed, h, w, noise):
    rng = np.random.default_rng(seed)
    image = np.zeros((h, w, 3), np.uint8)
    image[:] = rng.integers(0, 256, 3)
    image[h // 3 :, : w // 2] = rng.integers(0, 256, 3)
    image = np.clip(image + rng.normal(0, noise, image.shape), 0, 255).astype(np.uint8)
    np.testing.assert_array_equal(_flat_pixels(image), _flat_pixels_reference(image))


@hsettings(max_examples=40, deadline=None)
@given(st.binary(max_size=5000), st.integers(1, 4))
def test_reused_zstd_writes_zstandards_bytes(data, repeat):
    import zstandard

    import grc.logs.writer  # noqa: F401 - installs the reused compressor
    import mcap.writer

    for _ in range(repeat):  # reuse: the compressor keeps no state between frames
        assert mcap.writer.zstandard.compress(data * repeat) == zstandard.compress(data * repeat)
