"""`sim.physics.borrow`: owner-free array views inside kernels, and the step's refcounts."""

from __future__ import annotations

import sys
import warnings

import numpy as np
from numba import njit

from sim.physics import VehicleModel, load_airframe
from sim.physics import layout as L
from sim.physics.borrow import borrow


@njit(cache=False)
def _scale_rows_through_borrowed_views(a, k):
    b = borrow(a)
    row = b[1]
    for j in range(row.shape[0]):
        row[j] *= k
    return b[0, 0] + b[1, 0]


def test_borrowed_view_reads_and_writes_the_original_array():
    a = np.arange(6.0).reshape(2, 3)
    assert _scale_rows_through_borrowed_views(a, 10.0) == 0.0 + 30.0
    assert a.tolist() == [[0.0, 1.0, 2.0], [30.0, 40.0, 50.0]]


def test_borrowing_kernels_leave_every_reference_count_as_it_was():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = VehicleModel(load_airframe("x500"), spawn_alt_m=10.0, seed=3)
    view = model.view()
    hover = [model.hover_throttle()] * 4
    model.advance_fast(hover, 0.0025, out=view.buf)
    counts = [sys.getrefcount(a) for a in (model._mem, model._noise_block, view.buf)]
    for _ in range(200):
        model.advance_fast(hover, 0.0025, out=view.buf)
        model.outputs_into(view.buf)
    assert [sys.getrefcount(a) for a in (model._mem, model._noise_block, view.buf)] == counts
    assert np.all(np.isfinite(view.buf)) and abs(view.pos_ned_m[2] + 10.0) < 0.5
    assert view.buf.shape == (L.N_VIEW,)
