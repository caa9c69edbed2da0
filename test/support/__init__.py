"""Helpers shared by the tests and the benchmarks: robots and controllers (:mod:`.robots`), bag reading
(:mod:`.bags`), ROS domains per test process (:mod:`.domains`) and nodes on a private domain with a
listener (:mod:`.ros`). The test folder is on ``sys.path`` under pytest; a benchmark puts it there."""
