"""The live figure's cheap redraw (piezoctl.logs.live_view), headless with Agg: the display
decimation keeps what a reader must see, the axis limits change rarely, a blitted frame
shows the same traces as a full redraw."""

from __future__ import annotations

import numpy as np
import pytest
from piezoctl.logs.live_view import LiveView, axis_limits, minmax_decimate, nice_ceil, time_limits


def test_minmax_decimate_keeps_a_one_sample_spike_and_the_ends():
    t = np.arange(100_000) * 1e-4
    x = np.sin(2 * np.pi * t)
    x[31_337] = 80.0
    td, xd = minmax_decimate(t, x, 1000)
    assert td.size <= 1001 and np.all(np.diff(td) >= 0)
    assert xd.max() == 80.0 and td[np.argmax(xd)] == t[31_337]
    assert xd.min() == x.min() and td[0] == t[0] and td[-1] == t[-1]
    small = np.arange(10.0)
    assert minmax_decimate(small, small, 1000)[1] is small  # short traces untouched


def test_axis_limits_change_only_when_the_data_leave_or_shrink():
    lim = axis_limits(None, 0.0, 10.0, floor=1e-3)
    assert lim == (-2.5, 12.5)
    assert axis_limits(lim, 1.0, 11.0, floor=1e-3) is lim  # inside: kept
    grown = axis_limits(lim, 0.0, 13.0, floor=1e-3)
    assert grown != lim and grown[0] <= 0.0 and grown[1] >= 13.0
    assert axis_limits(lim, 5.0, 5.5, floor=1e-3) != lim  # 0.5 of a 15 span: renewed
    flat = axis_limits(None, 2.0, 2.0, floor=0.2)
    assert flat[1] - flat[0] == pytest.approx(0.2)


def test_time_limits_move_rarely():
    assert nice_ceil(0.3) == 0.5 and nice_ceil(1.0) == 1.0 and nice_ceil(1.01) == 2.0
    lim = time_limits(None, 0.0, 0.05, 1.0)
    assert lim == (0.0, 1.0)
    changes, t = 0, 0.05
    while t < 5.0:  # a 5 s run seen at 20 Hz, every kept sample from 0
        new = time_limits(lim, 0.0, t, 1.0)
        changes += new != lim
        lim = new
        assert lim[0] <= 0.0 + 1e-12 and lim[1] >= t
        t += 0.05
    assert changes == 2  # 1 -> 2 -> 5 s: the 1-2-5 widths at least 1.5 x the span
    # scrolling: 2 s kept -> a 5 s width from the oldest sample; the next change 3 s later
    lim = time_limits((0.0, 10.0), 8.5, 10.5, 1.0)
    assert lim == (8.5, 13.5)
    assert time_limits(lim, 11.0, 13.0, 1.0) is lim
    assert time_limits(lim, 11.6, 13.6, 1.0) == (11.6, 16.6)


def _paper_like_frames(n: int) -> list[np.ndarray]:
    t = np.arange(50_000) * 1e-4
    r = np.where(t >= 0.1, 10e-6, 0.0)
    y = r * (1 - np.exp(-np.maximum(t - 0.1, 0) / 0.01)) + np.where(t >= 2.5, 1e-7, 0.0)
    u = 9.0 * (r / 10e-6) + np.where((t >= 0.1) & (t < 0.101), 50.0, 0.0)
    rows = np.column_stack([t, r, y, u])
    return [rows[: (k + 1) * rows.shape[0] // n] for k in range(n)]


def test_a_run_redraws_the_static_parts_rarely_and_the_png_follows(tmp_path):
    png = tmp_path / "v.png"
    view = LiveView(str(png), "test")
    assert view.blit
    frames = _paper_like_frames(100)
    sizes = set()
    for i, pts in enumerate(frames):
        view.draw(pts, f"frame {i}")
        sizes.add(png.stat().st_size)
    # t: 1 -> 2 -> 5 s (2 changes, test above); y: flat at 0 -> the step; u: the
    # first limits, the 50 V spike (>= 0.5 x 80 V: the limit lines); + the first draw
    assert view.frames == 100 and view.static_draws <= 8
    assert len(sizes) > 50  # the file changes with the traces
    view.close()
    # the run's duration known (sim / run pass it): the time axis is laid out once, so
    # the two time-axis changes (at t = 1 s and 2 s, after the step's) are not redrawn
    known = LiveView(str(png), "test", t_span=5.0)
    for i, pts in enumerate(frames):
        known.draw(pts, f"frame {i}")
    assert known.lims["t"] == (0.0, 5.0)
    assert known.static_draws == view.static_draws - 2
    known.close()


def test_a_blitted_frame_is_the_full_redraw_but_for_the_spines(tmp_path):
    pts = _paper_like_frames(4)[-1]
    img, spines = {}, None
    for blit in (True, False):
        v = LiveView(str(tmp_path / f"{blit}.png"), "test", blit=blit)
        v.draw(pts, "same status")
        img[blit] = np.asarray(v.fig.canvas.buffer_rgba())[..., :3].copy()
        h = img[blit].shape[0]
        # the axes frames (spines): drawn over the traces in a full redraw, under them
        # when blitting; pixel rows counted from the top, +-1 pixel of antialiasing
        spines = np.zeros(img[blit].shape[:2], bool)
        for ax in (v.ay, v.au):
            x0, y0, x1, y1 = ax.get_window_extent().extents
            for x in (x0, x1):
                spines[:, max(0, int(x) - 1):int(x) + 2] = True
            for y in (y0, y1):
                spines[max(0, int(h - y) - 1):int(h - y) + 2, :] = True
        v.close()
    diff = np.any(img[True] != img[False], axis=-1)
    assert not np.any(diff & ~spines), np.argwhere(diff & ~spines)[:5]
    # and the frame has the traces: the tip's colour (C0) and the voltage's (C1)
    for colour in ((31, 119, 180), (255, 127, 14)):
        assert np.any(np.all(np.abs(img[True].astype(int) - colour) < 40, axis=-1))


def test_the_feed_thins_blocks_keeping_spikes_of_tip_and_voltage():
    from piezoctl.logs.live import MAX_POINTS, _thin

    rng = np.random.default_rng(0)
    for n in (MAX_POINTS + 1, 500, 5000, 123_457):  # one 50 ms block at 10 kHz; backlogs
        rows = np.column_stack([np.arange(n) * 1e-4, np.zeros(n), rng.normal(size=n),
                                rng.normal(size=n)])
        rows[n // 3, 3], rows[n // 2, 2] = 80.0, -50.0
        out = _thin(rows, MAX_POINTS)
        assert out.shape[0] <= MAX_POINTS and np.all(np.diff(out[:, 0]) > 0)
        assert out[:, 3].max() == 80.0 and out[:, 2].min() == -50.0
        assert out[0, 0] == rows[0, 0] and out[-1, 0] == rows[-1, 0]
        # every kept row is a row of the block, unchanged
        np.testing.assert_array_equal(out, rows[np.rint(out[:, 0] / 1e-4).astype(int)])
