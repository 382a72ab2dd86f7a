"""Targets that ``run_isolated`` runs in an engine process of its own, for the tests of that isolation.

They live apart from the test modules so that the child imports only this (and
``siam.export.verify``), not the whole CLI that a test module imports: each child then starts in
about a second and a half instead of six.
"""

import ctypes
import os
import time

from siam.errors import ObjectFormatError
from siam.export.verify import CheckRow

LOADED = CheckRow("mujoco", "load", True, None, "", "1 movable joint")


def segfault_in_sweep(channel):
    channel.start("load")
    channel.add(LOADED)
    channel.start("sweep joint_door")
    ctypes.string_at(0)  # reads address 0: SIGSEGV


def abort_on_load(channel):
    channel.start("load")
    os.abort()


def hang_in_gravity(channel):
    channel.start("load")
    channel.add(LOADED)
    channel.start("gravity")
    time.sleep(600)


def raise_format_error(channel):
    channel.add(LOADED)
    raise ObjectFormatError("bad model (raised in the child)")


def finish(channel, rows):
    for row in rows:
        channel.start(row.check)
        channel.add(row)
