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
The tests' service calls: every one with a deadline, and asked again where that is safe.

A reply sent before DDS has matched the client's reply reader is dropped, and a test that
then waited on ``call_async`` alone waited forever (issue 25: a watcher's ``~/pause`` call
got no answer in 60 s).  Every test calls through :func:`call`, which is the package's
:func:`flapper_ros.nodes.calls.call_with_retry` with the tests' generous deadlines.
"""

from __future__ import annotations

from typing import Any

from flapper_ros.nodes.calls import call_with_retry

# A whole call [s] (a loaded machine takes seconds to match a new client), and one attempt.
DEADLINE = 60.0
ATTEMPT_TIMEOUT = 5.0
# The services whose requests must not be sent twice (each would act again).
NOT_IDEMPOTENT = ('/reset', '/step')


def call(executor, client, request, *, timeout: float = DEADLINE,
         idempotent: bool | None = None) -> Any:
    """
    Call ``client`` with ``request``, spinning ``executor``; return the response.

    :param idempotent: whether it may be sent again; by default every service's request but
        ``~/reset``'s and ``~/step``'s.
    :raises CallError: (an assertion's failure, to pytest) without an answer in ``timeout``.
    """
    if idempotent is None:
        idempotent = not client.srv_name.endswith(NOT_IDEMPOTENT)
    return call_with_retry(client, request, executor=executor, deadline=timeout,
                           attempt_timeout=min(ATTEMPT_TIMEOUT, timeout), idempotent=idempotent)
