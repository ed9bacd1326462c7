"""Laser scans that contradict their stream are dropped, never acted on."""

import numpy as np
import pytest
from rvmtd_ros.scan_check import ScanCheck

GEOM = dict(angle_min=-np.pi / 2, angle_increment=np.pi / 180, range_min=0.05,
            range_max=8.0)


def _scan(check, ranges=None, stamp=10.0, pose_stamp=10.0, **geom):
    g = {**GEOM, **geom}
    ranges = np.full(181, 5.0) if ranges is None else ranges
    return check.check(ranges, g['angle_min'], g['angle_increment'], g['range_min'],
                       g['range_max'], stamp, pose_stamp)


def test_a_scan_that_fits_passes_unchanged():
    c = ScanCheck()
    r = np.linspace(0.1, 7.9, 181)
    r[3], r[4], r[5] = np.inf, -np.inf, np.nan  # REP 117's own values stay
    out, why = _scan(c, r)
    assert why is None and np.array_equal(out, r, equal_nan=True)
    assert c.dropped == 0 and c.cleaned == 0


@pytest.mark.parametrize('change, words', [
    (dict(ranges=np.full(360, 5.0)), 'beams 360 instead of 181'),
    (dict(angle_min=-np.pi), 'angle_min'),
    (dict(angle_increment=np.pi / 90), 'angle_increment'),
    (dict(range_max=30.0), 'range_max'),
])
def test_a_scan_with_other_geometry_than_the_first_is_dropped_naming_it(change, words):
    c = ScanCheck()
    assert _scan(c)[1] is None
    out, why = _scan(c, **change)
    assert out is None and words in why and c.dropped == 1
    assert _scan(c)[1] is None  # the stream's own scans still pass


def test_a_scan_from_another_clock_is_dropped():
    c = ScanCheck()
    out, why = _scan(c, stamp=1.7e9, pose_stamp=12.5)
    assert out is None and 'another clock' in why
    assert _scan(c, stamp=12.5, pose_stamp=12.5)[1] is None
    assert _scan(c, stamp=0.2, pose_stamp=0.2)[1] is None  # a restarted simulator's clock
    assert _scan(c, stamp=float('nan'))[0] is None


def test_negative_and_too_short_readings_carry_no_information():
    c = ScanCheck()
    r = np.full(181, 5.0)
    r[10], r[11] = -1.0, 0.01
    out, why = _scan(c, r)
    assert why is None and np.isnan(out[10]) and np.isnan(out[11]) and out[12] == 5.0
    assert c.cleaned == 2 and r[10] == -1.0  # the caller's array is left alone


def test_injected_scans_do_not_turn_into_collisions():
    """Scans that contradict the stream are dropped before the controller sees them: fed
    through the check, an agent's episode ends as without them."""
    from rvmtd_ros.agent import CompassStepper
    from rvmtd_ros.task import NavigationTask

    task = NavigationTask((20.0, 20.0), 1.0)

    def drive(inject):
        st, c = CompassStepper(task), ScanCheck()
        x, t, outcomes = 3.0, 1.0, []
        st.start(0, (x, 4.6, 0.0), t)
        for k in range(60):
            t += 0.1
            feeds = [(np.full(181, 5.0), t)]
            if inject and k % 4 == 0:
                feeds.insert(0, (np.full(181, 5.0), 1.7e9))  # a second publisher's clock
            for ranges, stamp in feeds:
                r, _ = _scan(c, ranges, stamp=stamp, pose_stamp=t)
                if r is None:
                    continue
                v, w, outcome = st.tick((x, 4.6, 0.0), stamp, r, np.linspace(
                    -np.pi / 2, np.pi / 2, 181), st.fresh_sonar(stamp))
                if outcome:
                    outcomes.append(outcome)
                    st.start(0, (x, 4.6, 0.0), stamp)
                x += 0.1 * v
        return outcomes, c.dropped

    clean, _ = drive(False)
    dirty, dropped = drive(True)
    assert dropped == 15 and dirty == clean and 'collision' not in clean
