"""``coopnav/LongCycle-v1``: the paper's team on a real modem's TDMA cycle.

Parameters: the ``Paper-v1`` layout and noise (CAUV survey at 1 m/s, three FAUVs
circling at 0.2 m/s, literal Q, R = 0.5 m^2), but 20 s acoustic slots and a
30-minute (1,800 s) mission. A WHOI Micro-Modem FH-FSK frame of 32 bytes takes
3.2 s at 80 bit/s, plus up to ~3 s of travel at 4 km and the turn-around, and
field one-way-travel-time networks cycle every 10-30 s; a 20 s slot per
vehicle is at the fast end of what four vehicles sharing one channel get
(guard time 4 s: replies from up to 6 km). Surfacing: 10 s up, 10 s down.
Budget: Fig. 8's rate (one FAUV surfacing event every 100 s).
"""

from ..config import preset
from . import Task
from ._common import MICRO_MODEM, OWTT_CYCLES, fig8_budget

_SCENARIO = preset("default").with_(
    name="task_long_cycle", observation_time=20.0, duration=1800.0,
    acoustic__guard_time=4.0, acoustic__schedule="external")

TASK = Task(
    name="LongCycle", version=1,
    description="20 s TDMA slots over a 30 min mission (4 AUVs, the paper's layout)",
    scenario=_SCENARIO, surfacing_budget=fig8_budget(_SCENARIO), time_scale=300.0,
    sources=(MICRO_MODEM, OWTT_CYCLES),
)
