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
Fast DDS profiles of our own: the recorder's readers keep their depth, the sim's writers, bursts.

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
per message received, not up front.  A profile the user set is left alone.

The simulator gets one of its own for its writers (:func:`use_writer_profile`): a reliable
writer restarts a timer, its "NACK suppression", with every message it sends
(``ReaderProxy::from_unsent_to_status``), and Fast DDS's default of 0 s makes that timer
fire at once, so each message woke DDS's event thread, a context switch per message
(measured unpaced at 1 kHz beside the recorder: that thread at 7-10 ms of CPU per
simulated second, 1.3 ms with a suppression of 10 ms).  The suppression only makes the
writer ignore a reader's request to resend a message within 10 ms of sending it, while
that message is still on its way.  A writer's history needs no profile: it holds its
depth (test_dds_profile).

Both profiles also give the participant a shared-memory transport of its own
(:data:`TRANSPORTS`), for the bursts flow control lets through (up to a window, half a
queue, per topic).  Fast DDS's shared-memory transport drops a message, as a lossy network
would, when the reader's port already holds ``port_queue_capacity`` descriptors not yet
processed ("Port ... full. Buffer dropped", ``SharedMemTransport::push_discard``), and when
the writer's segment has no free buffer (``Segment::recover_buffers`` then invalidates the
oldest one still queued); each participant's segment holds at most that capacity's number
of buffers, and the default capacity is 512 messages in a 512 kB segment.  The reliable
protocol then repairs every drop by a NACK and a resend, so nothing is lost, but the
repairs cost both sides more than the messages did and hold delivery up: measured here, a
writer sending 10 bursts of 5000 as fast as it could reached the reader at 1 400-7 000
msgs/s, 0.7-1.5 s late (median), with the reader's CPU at 17-28k messages a second; with a
port and segment for 16 384 messages, 19 000-42 000 msgs/s, 5-11 ms late, 110k messages a
CPU second.  That was the recorder's throughput collapsing whenever its publishers could
send faster than it took (``bench_recorder.py --blast``).  The UDPv4 transport beside it is
Fast DDS's default (the built-in transports are both of them; naming one's own replaces
both).

The participant also announces itself every 0.5 s (:data:`ANNOUNCEMENT_NS`), not Fast DDS's
3 s.  A participant that joins after another, as a sim started after a recorder, or a
``ros2 topic echo`` after a sim, announces itself five times in its first half second, and
the other answers at once; but here that answer was often lost (UDP alone too), and the
newcomer then learnt of the other only from its next periodic announcement.  Measured with
a sim started beside a subscriber's process: its first message came 3.6 s after the start
in 12 of 30 starts (each subscriber a fresh process) and in 4 of 32 (one process,
``bench/bench_discovery.py``), against 0.4-0.9 s in the others; with the subscriber's
participant on this profile, in none of 62, the late ones at 1.1-1.7 s.  An announcement
is one small datagram to each known participant.
"""

from __future__ import annotations

import os
from pathlib import Path
import tempfile

PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')

# A Fast DDS profiles document holding the participant's transports and one default endpoint
# profile (a data_reader or data_writer).
PROFILES = """<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
{transports}
{body}
  </profiles>
</dds>
"""

# Messages the shared-memory transport can hold in flight, per reader's port and per
# writer's segment: more than every window of flow control on a port at once (four topics
# at 5000 is 20 000, but the reader's DDS thread empties the port as they come).
SHM_MESSAGES = 16384
# The writer's segment then holds that many of the simulator's messages (about 250 bytes
# each with their RTPS headers) [bytes].
SHM_SEGMENT = 4 * 1024 * 1024
# The default participant: UDPv4 as Fast DDS's built-in, shared memory with room for bursts.
TRANSPORTS = """    <transport_descriptors>
      <transport_descriptor>
        <transport_id>flapper_shm</transport_id>
        <type>SHM</type>
        <segment_size>{segment}</segment_size>
        <port_queue_capacity>{messages}</port_queue_capacity>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>flapper_udp</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="flapper_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseAnnouncement>
              <sec>0</sec>
              <nanosec>{announcement_ns}</nanosec>
            </leaseAnnouncement>
          </discovery_config>
        </builtin>
        <userTransports>
          <transport_id>flapper_shm</transport_id>
          <transport_id>flapper_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>"""

READER = """    <data_reader profile_name="flapper_recorder_reader" is_default_profile="true">
      <topic>
        <resourceLimitsQos>
          <max_samples>{samples}</max_samples>
          <max_instances>1</max_instances>
          <max_samples_per_instance>{samples}</max_samples_per_instance>
        </resourceLimitsQos>
      </topic>
    </data_reader>"""

# The simulator's writers: a NACK suppression of 10 ms (see the module's docstring) [ns].
WRITER = """    <data_writer profile_name="flapper_sim_writer" is_default_profile="true">
      <times>
        <nackSupressionDuration>
          <sec>0</sec>
          <nanosec>{suppression_ns}</nanosec>
        </nackSupressionDuration>
      </times>
    </data_writer>"""
NACK_SUPPRESSION_NS = 10_000_000
# The participant's announcement period, Fast DDS's 3 s otherwise (see the module's text).
ANNOUNCEMENT_NS = 500_000_000


def reader_profile(samples: int) -> str:
    """Return a Fast DDS XML profile whose default reader keeps up to ``samples`` messages."""
    return PROFILES.format(transports=_transports(), body=READER.format(samples=int(samples)))


def writer_profile() -> str:
    """Return the Fast DDS XML profile of the simulator's writers."""
    return PROFILES.format(transports=_transports(),
                           body=WRITER.format(suppression_ns=NACK_SUPPRESSION_NS))


def _transports() -> str:
    return TRANSPORTS.format(segment=SHM_SEGMENT, messages=SHM_MESSAGES,
                             announcement_ns=ANNOUNCEMENT_NS)


def participant_profile() -> str:
    """Return the Fast DDS XML profile of the participant alone (transports, announcements)."""
    return PROFILES.format(transports=_transports(), body='')


def use_participant_profile() -> Path | None:
    """
    Give this process's Fast DDS participant the profile of :func:`participant_profile`.

    As :func:`use_reader_profile`: before the first node, and not over the user's profile.
    """
    return _use_profile(participant_profile())


def use_reader_profile(samples: int) -> Path | None:
    """
    Make this process's Fast DDS readers keep up to ``samples`` messages each.

    Call before the first node is created.  Nothing is done if the user set a Fast DDS
    profile, or the middleware is not Fast DDS.

    :return: the profile file written (remove it once the node exists), or None.
    """
    return _use_profile(reader_profile(samples))


def use_writer_profile() -> Path | None:
    """
    Give this process's Fast DDS writers the simulator's profile (:func:`writer_profile`).

    As :func:`use_reader_profile`: before the first node, and not over the user's profile.
    """
    return _use_profile(writer_profile())


def _use_profile(text: str) -> Path | None:
    if any(os.environ.get(name) for name in PROFILE_VARIABLES):
        return None
    rmw = os.environ.get('RMW_IMPLEMENTATION', '')
    if rmw and not rmw.startswith('rmw_fastrtps'):
        return None
    handle, name = tempfile.mkstemp(prefix='flapper_dds_', suffix='.xml')
    with os.fdopen(handle, 'w') as file:
        file.write(text)
    os.environ[PROFILE_VARIABLES[0]] = name
    return Path(name)
