"""A bursty CPU load: busy for U(5, 50) ms, then asleep for U(5, 50) ms, until killed.

About half a core on average, in bursts as long as a few of the 5 ms control periods: the
load of other work on a shared machine, which a constant busy loop (the pinned hog) does not
reproduce (the scheduler then settles on one core for it). ``python3 tools/burst_load.py SEED``.
"""

import random
import sys
import time

random.seed(int(sys.argv[1]) if len(sys.argv) > 1 else 0)
while True:
    end = time.perf_counter() + random.uniform(0.005, 0.05)
    while time.perf_counter() < end:
        pass
    time.sleep(random.uniform(0.005, 0.05))
