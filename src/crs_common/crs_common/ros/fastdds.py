"""The project's Fast DDS profile (``fastdds_profile.xml`` beside this module): reliable writers send a heartbeat every
100 ms instead of Fast DDS's default 3 s, so that a lost sample is resent within about 0.1 s.

It was added (session 5) for the 3.1-s stalls of ``scripts/bench_latency.py`` at 100 Hz, on the guess that a sample
lost between two processes waited for the next heartbeat (3 s by default). They were not that: a trace of every
publish and take (``bench_latency.py --trace``, session 7) showed samples overwritten in the depth-10 queues of a
node that stalled 130-340 ms (its first log line, see ``crs_common.ros.node.prepare_spin``; twice a whole process,
its DDS receptions included, not explained), and the 3.1 s was the benchmark pairing later commands with earlier
frames after such a loss. Whether rmw_fastrtps's writers take this heartbeat period is not verified; it cost nothing
measurable per publish (session 6), so it stays. The profile is applied by pointing
``FASTRTPS_DEFAULT_PROFILES_FILE`` (what Fast DDS 2.14 reads when it makes the first participant of a process; child
processes inherit it) at the file, when the variable is unset and no ``DEFAULT_FASTRTPS_PROFILES.xml`` is in the
working directory: a user's own profile always wins. Importing :mod:`crs_common.ros` applies it, so every node, test
and benchmark of the project (the relay chain included) runs with the same setting.
"""

from __future__ import annotations

import os
from pathlib import Path

#: the environment variable Fast DDS 2.x reads for its XML profiles
PROFILES_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
#: the file Fast DDS 2.x loads from the working directory when the variable is unset
WORKING_DIRECTORY_PROFILES = "DEFAULT_FASTRTPS_PROFILES.xml"
PROFILE = Path(__file__).with_name("fastdds_profile.xml")


def apply_project_profile() -> Path | None:
    """Point :data:`PROFILES_ENV` at :data:`PROFILE` unless the user has a profile of their own (the variable set,
    or a ``DEFAULT_FASTRTPS_PROFILES.xml`` in the working directory); returns the profile file in effect (None:
    Fast DDS's built-in defaults, never the case after this call unless the project file is missing)."""
    current = os.environ.get(PROFILES_ENV)
    if current:
        return Path(current)
    if Path(WORKING_DIRECTORY_PROFILES).is_file():
        return Path(WORKING_DIRECTORY_PROFILES).resolve()
    if not PROFILE.is_file():
        return None
    os.environ[PROFILES_ENV] = str(PROFILE)
    return PROFILE
