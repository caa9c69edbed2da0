"""``swim``, the project's launcher (no ROS launch system comes as a wheel), in three parts:

- :mod:`.plan`: arguments and params file in, a frozen plan out (pure, unit-tested);
- :mod:`.processes` and :mod:`.ros.domain`: the children (one spawn function, scheduling, death
  signal, stop) and the choice of a ROS domain;
- :mod:`.progress` and :mod:`.ros.watcher`: what the launcher knows of a running swim (ROS-free) and
  the thin node that feeds it;

:mod:`.cli` ties them together; :mod:`.ros.composed` is the one-process form of the three nodes.
"""
