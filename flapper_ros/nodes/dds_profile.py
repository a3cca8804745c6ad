# Copyright 2026 flapper_ros developers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
The recorder's own Fast DDS profile: a reader queue holds as many messages as its depth.

rmw_fastrtps sets a reader's history depth from the ROS QoS but leaves Fast DDS's resource
limits at their defaults, and those keep at most 5000 messages per reader
(``ResourceLimitsQosPolicy.max_samples``): the recorder's queues of 10000 (``--queue-depth``)
held 5000.  A reliable reader refuses each message beyond that until the recorder takes
some, and the writer resends it: measured here, a reader that took nothing while 10000
messages came on each of three topics kept 5000 of each, spent 26 CPU seconds on the
refusals meanwhile, and the writer still waited for acknowledgements minutes later; a
keep-last writer whose own history moves on meanwhile loses the refused messages.

So before its node exists, the recorder points Fast DDS (``FASTRTPS_DEFAULT_PROFILES_FILE``)
at a profile of its own whose default reader may keep as many messages as the deepest
queue it accepts; the depth itself (keep last) still bounds each queue, and memory is taken
per message received, not up front.  A profile the user set is left alone.  Other
processes (the simulator) are not affected.
"""

from __future__ import annotations

import os
from pathlib import Path
import tempfile

PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')

PROFILE = """<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <data_reader profile_name="flapper_recorder_reader" is_default_profile="true">
      <topic>
        <resourceLimitsQos>
          <max_samples>{samples}</max_samples>
          <max_instances>1</max_instances>
          <max_samples_per_instance>{samples}</max_samples_per_instance>
        </resourceLimitsQos>
      </topic>
    </data_reader>
  </profiles>
</dds>
"""


def reader_profile(samples: int) -> str:
    """Return a Fast DDS XML profile whose default reader keeps up to ``samples`` messages."""
    return PROFILE.format(samples=int(samples))


def use_reader_profile(samples: int) -> Path | None:
    """
    Make this process's Fast DDS readers keep up to ``samples`` messages each.

    Call before the first node is created.  Nothing is done if the user set a Fast DDS
    profile, or the middleware is not Fast DDS.

    :return: the profile file written (remove it once the node exists), or None.
    """
    if any(os.environ.get(name) for name in PROFILE_VARIABLES):
        return None
    rmw = os.environ.get('RMW_IMPLEMENTATION', '')
    if rmw and not rmw.startswith('rmw_fastrtps'):
        return None
    handle, name = tempfile.mkstemp(prefix='flapper_recorder_', suffix='.xml')
    with os.fdopen(handle, 'w') as file:
        file.write(reader_profile(samples))
    os.environ[PROFILE_VARIABLES[0]] = name
    return Path(name)
