"""The restart check of tests/slew_checks.py on recordings whose verdict is known (no ROS).

A plant takes each command when it arrives, so right after the killed node's last write it may still
show that node's previous command: found by the heavy stress set (a ramp's penultimate step, element 0
only, written by the simulator 1 ms after the node's last write); the check must accept that and
still refuse a plant that goes back, carries a value nobody commanded, or never carries the held
command."""

from __future__ import annotations

import numpy as np
from slew_checks import plant_before_first_command

#: the held command of the failed run, N
HELD = np.array([10.15326376, 9.82799823, 5.39481986, 9.6517629, 4.20438811, 9.54034987, 5.17542051,
                 9.4313668, 9.55675416])  # fmt: skip
E0 = np.eye(9)[0]
PENULTIMATE = HELD - 0.14603912 * E0  # the ramp's last step moved only the farthest tendon
OLD = [PENULTIMATE - 0.4 * E0, PENULTIMATE, HELD, HELD]  # the killed node's writes
FIRST = HELD - 0.4  # the restarted node's first command (one capped step)
T_OLD, S0 = 100.0, 103.0


def _plant(*samples):
    """(source time, tensions) at 10 ms steps from just after T_OLD."""
    return [(T_OLD + 0.001 + 0.01 * k, np.asarray(x, float)) for k, x in enumerate(samples)]


def test_a_plant_that_had_not_yet_taken_the_last_command_passes():
    plant = _plant(PENULTIMATE, HELD, HELD, HELD)
    assert plant_before_first_command(plant, OLD, FIRST, T_OLD, S0) == []


def test_the_first_commands_plain_copy_before_its_stamped_write_passes():
    plant = _plant(HELD, HELD, FIRST)
    assert plant_before_first_command(plant, OLD, FIRST, T_OLD, S0) == []


def test_samples_outside_the_window_do_not_count():
    plant = [(T_OLD - 0.5, np.zeros(9)), *_plant(HELD), (S0 + 0.01, FIRST - 0.4)]
    assert plant_before_first_command(plant, OLD, FIRST, T_OLD, S0) == []


def test_a_plant_that_goes_back_to_an_earlier_command_fails():
    plant = _plant(HELD, PENULTIMATE, HELD)
    odd = plant_before_first_command(plant, OLD, FIRST, T_OLD, S0)
    assert len(odd) == 1 and np.array_equal(odd[0][1], PENULTIMATE)


def test_a_value_nobody_commanded_fails_before_and_after_the_held_command():
    stray = HELD.copy()
    stray[3] += 0.01
    for plant in (_plant(stray, HELD), _plant(HELD, stray)):
        odd = plant_before_first_command(plant, OLD, FIRST, T_OLD, S0)
        assert len(odd) == 1 and np.array_equal(odd[0][1], stray)


def test_a_plant_that_starts_from_tension_min_fails():
    """The defect the restart test was written for: the plant dropped to tension_min (0 N)."""
    plant = _plant(HELD, np.zeros(9))
    assert len(plant_before_first_command(plant, OLD, FIRST, T_OLD, S0)) == 1


def test_no_sample_of_the_held_command_fails():
    assert plant_before_first_command(_plant(PENULTIMATE), OLD, FIRST, T_OLD, S0) != []
    assert plant_before_first_command([], OLD, FIRST, T_OLD, S0) != []
