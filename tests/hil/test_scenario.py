"""hil.scenario: the link health the system may drive on (closed-loop runs: tests/system)."""

import uuid
from types import SimpleNamespace

from hil.bus import open_bus
from hil.scenario import link_usable
from recovery.can.link import CommandLink, LinkState
from recovery.config import load_config


def test_the_system_may_drive_on_a_starting_or_ok_link_only():
    assert link_usable(SimpleNamespace(state=LinkState.STARTING))
    assert link_usable(SimpleNamespace(state=LinkState.OK))
    for state in (LinkState.DEGRADED, LinkState.ERROR, LinkState.FAILED, LinkState.CLOSED):
        assert not link_usable(SimpleNamespace(state=state)), state


def test_a_fresh_link_is_starting_and_usable():
    """Before the first UGV_STATUS the link is STARTING (the comparison the scenario once made
    against the value "STARTING" never matched it)."""
    config = load_config()
    bus = open_bus("virtual", f"scenario-test-{uuid.uuid4().hex[:8]}")
    link = CommandLink.from_config(bus, config.can, config.limits)
    try:
        health = link.health(0.0)
        assert health.state is LinkState.STARTING and link_usable(health)
    finally:
        link.close()
        bus.shutdown()

