"""The first publisher of an input is locked in; another one makes the node refuse and report."""

from snake_sim.ros.publisher_lock import PublisherLock

SIM, STRAY, RESTARTED = b"\x01" * 16, b"\x02" * 16, b"\x03" * 16


def test_the_first_publisher_is_trusted_and_a_second_is_an_intruder():
    lock = PublisherLock("/snake/applied_work")
    lock.on_graph([(SIM, "simulator")])
    assert lock.admit(1) and lock.problem is None
    lock.on_graph([(SIM, "simulator"), (STRAY, "intruder")])
    assert not lock.admit(2) and lock.refused == 1
    assert "a second publisher of /snake/applied_work (node 'intruder', besides 'simulator')" in lock.problem
    lock.on_graph([(SIM, "simulator")])  # the stray one left: its messages stay refused, the run stays untrusted
    assert lock.admit(1) and lock.problem is not None


def test_a_restarted_publisher_is_locked_in_and_two_at_the_start_are_an_intruder():
    lock = PublisherLock("/snake/odom")
    lock.on_graph([(SIM, "simulator")])
    lock.on_graph([])
    lock.on_graph([(RESTARTED, "simulator")])
    assert lock.gid == RESTARTED and lock.problem is None
    early = PublisherLock("/snake/odom")
    early.on_graph([(STRAY, "player"), (SIM, "simulator")])
    assert early.gid is None and "several publishers of /snake/odom from the start (nodes player, simulator)" in (
        early.problem)


def test_a_message_seen_with_several_publishers_is_refused_even_if_the_graph_missed_them():
    lock = PublisherLock("/snake/guidance")
    assert not lock.admit(2)
    assert lock.problem.startswith("refused messages on /snake/guidance")
    assert PublisherLock("/x").admit(0)  # a publisher gone while its message was queued


def test_names_that_discovery_gives_late_replace_the_placeholder():
    lock = PublisherLock("/snake/odom")
    lock.on_graph([(SIM, "_NODE_NAME_UNKNOWN_")])
    lock.on_graph([(SIM, "_NODE_NAME_UNKNOWN_"), (STRAY, "_NODE_NAME_UNKNOWN_")])
    assert "(node '(not yet named)')" in lock.problem
    lock.on_graph([(SIM, "simulator"), (STRAY, "player")])
    assert "(node 'player', besides 'simulator')" in lock.problem
