"""Golden test: a tiny network with a fixed seed reproduces stored outputs (tests/model/golden/)."""

from __future__ import annotations

import numpy as np

from tests.model.golden.make_golden import OUT, golden_inputs, golden_outputs


def test_tiny_network_reproduces_the_stored_outputs():
    stored = np.load(OUT)
    crops = golden_inputs()
    np.testing.assert_array_equal(crops, stored["crops"])
    quality, heatmap = golden_outputs(crops)
    np.testing.assert_allclose(quality, stored["quality"], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(heatmap, stored["heatmap"], rtol=1e-6, atol=1e-6)
    # the heatmap's structure (it sits near the prior bias), not only its offset
    np.testing.assert_allclose(heatmap - heatmap.mean(), stored["heatmap"] - stored["heatmap"].mean(), atol=1e-6)
    assert np.ptp(stored["heatmap"]) > 1e-5
