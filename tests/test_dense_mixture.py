"""validation/dense_mixture.py (issue 28, why dense mixtures stop): its brute-force overlap
finder on planted contacts with closed-form overlaps, across the periodic boundary, and its
argument checks."""

from __future__ import annotations

import argparse

import numpy as np
import pytest
from conftest import load_script

dm = load_script("validation/dense_mixture.py")


def test_largest_overlaps_of_planted_contacts_by_kind():
    # two intruders (diameter 1.5) 1.2 apart: delta / reach = (1.5 - 1.2) / 1.5 = 0.2; an
    # intruder and a grain (1.0) 1.0 apart: (1.25 - 1.0) / 1.25 = 0.2 against a second such pair
    # at 1.2: 0.04; two grains 0.9 apart across the periodic boundary (x = 0.3 and 9.4 in a box
    # of 10): (1 - 0.9) / 1 = 0.1; float64 positions, so 1e-12 is round-off
    L = 10.0
    x = np.array([[2.0, 2.0], [3.2, 2.0], [6.0, 6.0], [0.3, 8.0], [7.0, 6.0], [9.4, 8.0], [6.0, 4.8]])
    diameter = np.array([1.5, 1.5, 1.5, 1.0, 1.0, 1.0, 1.0])
    got = dm.largest_overlaps(x, diameter, 3, L)
    assert got["intruder-intruder"] == pytest.approx(0.2, abs=1e-12)
    assert got["intruder-grain"] == pytest.approx(0.2, abs=1e-12)
    assert got["grain-grain"] == pytest.approx(0.1, abs=1e-12)


def test_no_contact_of_a_kind_is_zero():
    x = np.array([[1.0, 1.0], [5.0, 5.0], [8.0, 1.0]])
    got = dm.largest_overlaps(x, np.array([1.5, 1.0, 1.0]), 1, 10.0)
    assert got == dict.fromkeys(dm.KINDS, 0.0)


@pytest.mark.parametrize("text", ["k=1e5", "dt=5e-4", "k=1e5,dt=", "k=1e5,tau=1", "k1e5,dt=5e-4"])
def test_a_variant_needs_k_and_dt(text):
    with pytest.raises(argparse.ArgumentTypeError, match="--variant"):
        dm.parse_variant(text)


def test_a_variant_parses():
    assert dm.parse_variant("k=2.5e4,dt=5e-4") == {"k": 2.5e4, "dt": 5e-4}


def test_series_columns_keep_every_sample_to_four_digits():
    rows = [{"t": 0.05, "grain_speed": 1.234567}, {"t": 0.1, "grain_speed": 0.000123456}]
    got = dm.series_columns(rows)
    assert got == {"t": [0.05, 0.1], "grain_speed": [1.235, 0.0001235]}
    assert dm.series_columns([]) == {}
