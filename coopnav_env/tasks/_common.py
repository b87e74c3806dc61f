"""Shared pieces of the task files: published figures and the Fig. 8-rate budget."""

from __future__ import annotations

from .. import schedules
from ..config import ScenarioConfig

#: Published figures the tasks cite (short references; details in each task's docstring).
MICRO_MODEM = ("Freitag et al., 'The WHOI Micro-Modem: an acoustic communications and "
               "navigation system for multiple platforms', OCEANS 2005: FH-FSK at 80 bit/s "
               "in 32-byte frames, 25 kHz band, ranges of a few km")
OWTT_CYCLES = ("Eustice, Singh, Whitcomb, 'Synchronous-clock one-way-travel-time acoustic "
               "navigation for underwater vehicles', J. Field Robotics 28(1), 2011; Webster "
               "et al., J. Field Robotics 29(4), 2012: modem cycles of 10-30 s")
DR_DRIFT = ("Paull, Saeedi, Seto, Li, 'AUV navigation and localization: a review', IEEE J. "
            "Oceanic Eng. 39(1), 2014: DVL-aided dead reckoning drifts ~0.1-1 % of the "
            "distance travelled, compass and speed log alone several %")
REMUS_SPEED = ("REMUS 100 survey speed ~1.5 m/s (3 kn) (Hydroid specification; Bell, "
               "DSTO-TR-2916, 2013)")
ASCENT = ("AUV ascent/descent at ~0.5 m/s: 1.5 m/s forward speed at a ~20 deg pitch")
GPS_TTFF = ("GPS time to fix after surfacing ~30 s (warm start of u-blox class receivers, "
            "26-30 s; wave wash adds more)")
BAHR = ("Bahr, Leonard, Fallon, 'Cooperative localization for autonomous underwater "
        "vehicles', IJRR 28(6), 2009: 10 s modem cycles, ranges of hundreds of m")


def fig8_budget(scenario: ScenarioConfig, interval: float = 100.0, dwell: int = 1) -> float:
    """Team vehicle-seconds away from depth of the Fig. 8 rate in ``scenario``: one FAUV
    surfacing event every ``interval`` s (slots k > 0 with k % every == 0), each the
    ascent, ``dwell`` slots at the surface and the dive."""
    g = scenario.gps
    return schedules.fig8_budget(scenario.observation_time, scenario.n_slots, g.ascent_time,
                                 g.acquisition_time, g.descent_time, interval, dwell)
