"""A field that changes and stays changed (docs/ekf.md §A field that changes and stays changed):
a new field fixed in the world is learnt and the heading used again; a magnet fixed to the
board, or a field that only wanders, is never learnt."""
from __future__ import annotations

import numpy as np
import pytest

from attlog.estimation.config import EkfConfig
from attlog.estimation.ekf import run_ekf
from attlog.metrics import attitude_errors_deg
from attlog.types import FLAG_MAG_DISTURBED, FLAG_MAG_USED, FLAG_NEW_FIELD

DURATION = 300.0


def _run(flight, **settings):
    cfg = EkfConfig(declination_deg=flight.log.meta.extra["declination_deg"], **settings)
    return run_ekf(flight.log.imu, flight.log.mag, cfg)


def test_a_new_field_fixed_in_the_world_is_learnt(simulated):
    """room-change (seed 7): from 40 % of the flight the board turns next to a magnet fixed in
    the room, and the field it sees differs by 6–12 µT from the start-up one. After new_field_s
    of it the new field is the reference (flag 1024 once): the magnetometer is used again and the
    heading over the last minute is within 3°; with learning off the field stays disturbed to
    the end and the heading is worse."""
    flight = simulated("room-change", duration=DURATION, seed=7)
    learnt, never = _run(flight), _run(flight, new_field_s=np.inf)
    t = flight.log.imu.t
    new = t[learnt.result.flags & FLAG_NEW_FIELD != 0]
    change = 0.4 * DURATION
    assert len(new) >= 1 and change + 45.0 < new[0] < change + 90.0, new
    last = t > t[-1] - 60.0
    head = {name: attitude_errors_deg(r.result.q_nb, flight.truth.q_nb)[1] for name, r in
            (("learnt", learnt), ("never", never))}
    updates = last & (learnt.result.flags & FLAG_MAG_USED != 0)
    assert np.mean(learnt.result.flags[updates] & FLAG_MAG_DISTURBED != 0) < 0.2
    assert np.mean(never.result.flags[updates] & FLAG_MAG_DISTURBED != 0) > 0.8
    assert np.max(head["learnt"][last]) < 3.0
    assert np.sqrt(np.mean(head["learnt"][last] ** 2)) < np.sqrt(np.mean(head["never"][last] ** 2))


def test_a_magnet_on_the_board_is_never_learnt(simulated):
    """A magnet fixed to the board 8 cm away from 40 % of the flight: its field turns with the
    body, so its direction in the world does not hold while the body turns; it is never learnt
    and the heading stays on the gyro through it."""
    flight = simulated("magnet-attached-8cm", duration=DURATION, seed=7)
    run = _run(flight)
    assert np.any(run.result.flags & FLAG_MAG_DISTURBED)
    assert not np.any(run.result.flags & FLAG_NEW_FIELD)


@pytest.mark.parametrize("seed", [7, 8])
def test_learning_costs_nothing_on_a_wandering_field(simulated, seed):
    """The hard flight's field wanders around the Earth's (4° of heading, 2° of dip, 3 %) and is
    seen through its coning, misalignment and late magnetometer: whatever is learnt there, the
    attitude error is no worse than with learning off."""
    flight = simulated("hard-flight", duration=DURATION, seed=seed)
    t = flight.log.imu.t
    err = [np.sqrt(np.mean(attitude_errors_deg(r.result.q_nb, flight.truth.q_nb)[0][t > 30.0] ** 2))
           for r in (_run(flight), _run(flight, new_field_s=np.inf))]
    assert err[0] <= err[1] + 0.1, err
