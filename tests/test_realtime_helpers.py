"""The waits of both processes (bounded polling, then sleeping: wire/waits.py) and the
opt-in CPU each (wire/pinning.py)."""

import os
import socket
import threading
import time

import pytest

from quadarm_sim.tomlcheck import ConfigError
from quadarm_sitl.config import load_run_config
from quadarm_sitl.wire.pinning import pin_to_cpu
from quadarm_sitl.wire.waits import wait_readable, wait_readable_spin_first


@pytest.fixture
def pair():
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    a.bind(("127.0.0.1", 0))
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    yield a, b
    a.close()
    b.close()


def test_wait_readable_returns_nothing_at_the_deadline(pair):
    a, _ = pair
    start = time.perf_counter()
    assert wait_readable([a], start + 0.02, start + 0.01) == []
    assert time.perf_counter() >= start + 0.02


@pytest.mark.parametrize("poll_after_s", [0.0, 0.005, 1.0])   # polling, late polling, asleep
def test_wait_readable_wakes_on_a_datagram_while_asleep_or_polling(pair, poll_after_s):
    a, b = pair
    threading.Timer(0.01, lambda: b.sendto(b"x", a.getsockname())).start()
    start = time.perf_counter()
    ready = wait_readable([a], start + 2.0, start + poll_after_s)
    assert ready == [a] and a.recv(8) == b"x"
    assert time.perf_counter() - start < 1.5


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="no CPU affinity here")
def test_pinned_affinity_puts_the_two_processes_on_different_cpus():
    before = os.sched_getaffinity(0)
    try:
        cpus = []
        for role in ("simulator", "controller"):
            cpus.append(pin_to_cpu(role, 0, "pin"))
            os.sched_setaffinity(0, before)
        assert pin_to_cpu("simulator", 0, "off") is None
        if len(before) >= 2:
            assert cpus[0] != cpus[1] and set(cpus) <= before
            assert pin_to_cpu("simulator", 1, "pin") == sorted(before)[2 % len(before)]
        else:
            assert cpus == [None, None]
    finally:
        os.sched_setaffinity(0, before)


@pytest.mark.parametrize("spin_s", [0.0, 0.0002, 0.05])   # asleep, a short poll, polling
def test_spin_first_wakes_on_a_datagram_and_sleeps_after_the_spin(pair, spin_s):
    a, b = pair
    threading.Timer(0.01, lambda: b.sendto(b"x", a.getsockname())).start()
    start = time.perf_counter()
    cpu0 = time.process_time()
    ready = wait_readable_spin_first([a], start + 2.0, spin_s)
    assert ready == [a] and a.recv(8) == b"x"
    assert time.perf_counter() - start < 1.5
    if spin_s < 0.005:             # the wait slept: it did not burn the 10 ms on a CPU
        assert time.process_time() - cpu0 < 0.008
    start = time.perf_counter()
    assert wait_readable_spin_first([a], start + 0.02, spin_s) == []
    assert time.perf_counter() >= start + 0.02


def test_default_affinity_is_off_and_the_retired_settings_say_what_replaced_them():
    assert load_run_config().wire.cpu_affinity == "off"
    with pytest.raises(ConfigError, match=r"run\.wire\.cpu_affinity: \"auto\" pinned every "
                       r"pair .* \"off\" .* or \"pin\""):
        load_run_config(overrides={"wire": {"cpu_affinity": "auto"}})
    with pytest.raises(ConfigError, match=r"run\.wire\.lockstep_max_resends: .* "
                       r"lockstep_lost_after_s"):
        load_run_config(overrides={"wire": {"lockstep_max_resends": 20}})


def test_bad_realtime_settings_name_the_field():
    with pytest.raises(ConfigError, match=r"run\.wire\.cpu_affinity"):
        load_run_config(overrides={"wire": {"cpu_affinity": "pinned"}})
    with pytest.raises(ConfigError, match=r"run\.wire\.lockstep_spin_s"):
        load_run_config(overrides={"wire": {"lockstep_spin_s": 0.5}})
    with pytest.raises(ConfigError, match=r"run\.wire\.lockstep_lost_after_s"):
        load_run_config(overrides={"wire": {"lockstep_lost_after_s": 0.0}})
    with pytest.raises(ConfigError, match=r"run\.wire\.realtime_spin_s"):
        load_run_config(overrides={"wire": {"realtime_spin_s": 0.5}})
