"""`quadarm-sitl bench` (quadarm_sitl.bench.suite): how fast and how steady, against the floor of this machine.

Every figure is measured `repeats` times in this one run and reported as
{median, min, max}, beside its baseline measured in the same run:
- the unit that travels between machines: one Pinocchio `aba` call on the run's model,
  timed in the same run; the in-process tick and each of its parts (truth, sensors,
  reference, controller, failsafe, metrics, plant, log, the loop itself: they add up to
  the tick) in microseconds and in those ABA units (quadarm_sitl.bench.tick_cost);
- lockstep wire RTF (log on / off) and in-process RTF, against the floor: one plant step
  plus one controller step in a loop with no I/O;
- contention: 4 lockstep pairs at once (each `run` in its own namespace), their RTFs
  summed, over one pair alone (the same flight);
- real time: tick period and deadline misses against a bare 250 Hz pacing loop, and
  sensor-to-actuation latency against a bare UDP ping-pong between two processes;
- the cost per tick, broken down: plant, controller, MAVLink and CAN encode/decode,
  socket I/O, logging;
- the sweep speed-up: the wall time of 8 in-process flights flown by `quadarm-sitl sweep`
  (a local Ray instance, its start included) over the wall time of the same 8 flights
  flown one after another by `quadarm-sitl run`.
A benchmark is a tool: nothing here asserts a wall time.
"""
