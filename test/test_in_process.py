"""The composed nodes' hand-off queue (snake_sim.ros.in_process.Trampoline), with a stand-in executor."""

from snake_sim.ros.in_process import Trampoline


class TaskQueue:
    """An executor's create_task and spin_once, nothing else."""

    def __init__(self) -> None:
        self.tasks: list = []

    def create_task(self, callback) -> None:
        self.tasks.append(callback)

    def spin_once(self) -> None:
        self.tasks.pop(0)()


def test_deliveries_run_in_order_from_the_executor_never_inside_the_caller():
    executor, log = TaskQueue(), []
    trampoline = Trampoline(executor)

    def ping(k: int) -> None:  # each delivery posts the next, as a state's answer steps the simulator
        log.append(("ping", k))
        if k < 5:
            trampoline.post(pong, k)
        log.append(("ping done", k))

    def pong(k: int) -> None:
        log.append(("pong", k))
        trampoline.post(ping, k + 1)

    trampoline.post(ping, 0)
    assert log == [] and len(executor.tasks) == 1  # the poster's own work finishes first
    trampoline.post(ping, 100)  # one task serves everything queued
    assert len(executor.tasks) == 1
    executor.spin_once()
    assert log[:4] == [("ping", 0), ("ping done", 0), ("ping", 100), ("ping done", 100)]  # none nested
    assert [entry for entry in log if entry[0] == "ping"] == [("ping", k) for k in (0, 100, 1, 2, 3, 4, 5)]
    assert trampoline.delivered == len([e for e in log if e[0] != "ping done"]) and not executor.tasks


def test_a_long_chain_gives_the_executor_its_turn_and_a_closed_one_stops():
    executor = TaskQueue()
    trampoline = Trampoline(executor, budget=0.0)  # every delivery spends the budget
    count = [0]

    def step() -> None:
        count[0] += 1
        trampoline.post(step)

    trampoline.post(step)
    executor.spin_once()
    assert count[0] == 1 and len(executor.tasks) == 1  # the rest waits behind the executor's other work
    executor.spin_once()
    assert count[0] == 2
    trampoline.close()
    executor.spin_once()  # the task already scheduled finds nothing to do
    trampoline.post(step)
    assert count[0] == 2 and not executor.tasks
