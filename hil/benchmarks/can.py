"""``ugv-recovery bench can``: CAN link latency, throughput and watchdog reaction.

All on the virtual bus, carrier (CommandLink) and simulated ECU in separate threads:

* latency: CommandLink in thread mode at ``--rate`` Hz (default 50) while a control loop sets
  commands at 30 Hz; per TRACK_CMD, the time from ``bus.send`` on the carrier to the ECU
  accepting the frame (E2E checked, decoded), ms (median, p99);
* msgs_per_s: TRACK_CMD frames per second the link's encode + send path and the ECU's
  receive + check path sustain together (link in manual mode sending back to back, ECU thread);
* watchdog_ms: the carrier's transmit path is cut while driving at 0.5 m/s; ms from the ECU's
  last valid command to the watchdog commanding zero speed (fault bit set, set-point target 0;
  the worst of ``--trials``); stop_ms: from the last valid command until the measured track
  speeds are below 0.01 m/s (includes the fault ramp and the actuator lag).

Wall-clock measurements on a shared machine: figures vary with load.
"""

from __future__ import annotations

import argparse
import statistics
import time
import uuid
from typing import Any


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=10.0,
                        help="latency run length, s (default 10)")
    parser.add_argument("--rate", type=float, default=50.0, help="command rate, Hz (default 50)")
    parser.add_argument("--frames", type=int, default=5000,
                        help="frames of the throughput run (default 5000)")
    parser.add_argument("--trials", type=int, default=5, help="watchdog trials (default 5)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the command sequence")


def run(args: argparse.Namespace) -> dict[str, Any]:
    import can
    import numpy as np

    from hil.ecu import UgvEcu
    from recovery.can import CommandLink, Fault, TrackMode
    from recovery.can.bus import open_bus

    if args.seconds <= 0 or args.rate <= 0 or args.frames < 10 or args.trials < 1:
        raise SystemExit("bench can: --seconds, --rate > 0, --frames >= 10, --trials >= 1")

    class TimedBus(can.BusABC):
        """Carrier bus wrapper: stamps each TRACK_CMD's send time; can cut transmission."""

        def __init__(self, inner: can.BusABC) -> None:
            self.inner = inner
            self.sent_at: dict[int, float] = {}
            self.commands_sent = 0
            self.cut = False
            super().__init__(channel=inner.channel_info)

        def send(self, msg: can.Message, timeout: float | None = None) -> None:
            if self.cut:
                raise can.CanOperationError("transmit path cut (benchmark)")
            if msg.arbitration_id == 0x101:
                self.sent_at[msg.data[1] & 0x0F] = time.perf_counter()
                self.commands_sent += 1
            self.inner.send(msg, timeout)

        def _recv_internal(self, timeout: float | None):
            return self.inner.recv(timeout), False

        def shutdown(self) -> None:
            self.inner.shutdown()
            super().shutdown()

    def pair() -> tuple[TimedBus, can.BusABC, can.BusABC]:
        name = f"bench-can-{uuid.uuid4().hex[:8]}"
        inner = open_bus("virtual", name)
        return TimedBus(inner), inner, open_bus("virtual", name)

    rng = np.random.default_rng(args.seed)

    # ---------------------------------------------------------------- latency at 50 Hz
    carrier, inner, ugv = pair()
    latencies: list[float] = []

    def on_command(cmd, now: float) -> None:
        t_sent = carrier.sent_at.get(cmd.counter)
        if t_sent is not None:
            latencies.append(time.perf_counter() - t_sent)

    ecu = UgvEcu(ugv, on_command=on_command).start()
    link = CommandLink(carrier, command_rate_hz=args.rate).start()
    t_end = time.monotonic() + args.seconds
    while time.monotonic() < t_end:
        left, right = rng.uniform(0.1, 0.5, size=2)
        link.set_command(float(left), float(right))
        time.sleep(1 / 30)
    link.close()
    time.sleep(0.05)
    ecu.close()
    rejected_latency = ecu.rejected()
    for b in (carrier, ugv):
        b.shutdown()
    lat_ms = np.array(latencies[5:]) * 1000.0  # skip start-up

    # ---------------------------------------------------------------- throughput
    carrier, inner, ugv = pair()
    count = [0]
    n = args.frames

    def count_command(cmd, now: float) -> None:
        count[0] += 1

    ecu = UgvEcu(ugv, on_command=count_command).start()
    link = CommandLink(carrier, command_rate_hz=args.rate, send_timeout_s=1.0)
    period = 1.0 / args.rate
    t0 = time.perf_counter()
    for k in range(n):
        t_sim = k * period
        link.set_command(0.3, 0.3, stamp=t_sim)
        link.service(t_sim)   # about one TRACK_CMD per call (and a heartbeat every 5th)
    deadline = time.monotonic() + 60.0
    while count[0] + ecu.rejected() < carrier.commands_sent and time.monotonic() < deadline:
        time.sleep(0.0002)
    elapsed = time.perf_counter() - t0
    ecu.close()
    throughput_rejected = ecu.rejected()
    msgs_per_s = count[0] / elapsed
    for b in (carrier, ugv):
        b.shutdown()

    # ---------------------------------------------------------------- watchdog
    carrier, inner, ugv = pair()
    ecu = UgvEcu(ugv).start()
    link = CommandLink(carrier, command_rate_hz=args.rate).start()
    reaction_ms: list[float] = []
    stop_ms: list[float] = []

    def wait_for(predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            link.set_command(0.5, 0.5)
            if predicate():
                return True
            time.sleep(0.001)
        return False

    for _ in range(args.trials):
        if not wait_for(lambda: ecu.mode is TrackMode.DRIVE and
                        min(ecu.plant.track_speeds) > 0.49, 10.0):
            raise RuntimeError("bench can: the ECU did not reach 0.5 m/s")
        trips = ecu.watchdog_trips
        carrier.cut = True
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            if max(abs(v) for v in ecu.plant.track_speeds) < 0.01:
                t_stop = time.monotonic()
                break
            time.sleep(0.0005)
        else:
            raise RuntimeError("bench can: the ECU did not stop after the link was cut")
        s = ecu.stats()
        if s.watchdog_trips != trips + 1 or not s.faults & Fault.WATCHDOG:
            raise RuntimeError("bench can: the watchdog did not trip")
        assert s.last_watchdog_time is not None and s.last_command_time is not None
        reaction_ms.append((s.last_watchdog_time - s.last_command_time) * 1000.0)
        stop_ms.append((t_stop - s.last_command_time) * 1000.0)
        carrier.cut = False
        link.request_rearm()   # the watchdog latched (issue 14): the explicit re-arm
    link.close()
    ecu.close()
    for b in (carrier, ugv):
        b.shutdown()

    figures = {
        "latency_ms_median": round(float(np.median(lat_ms)), 3),
        "latency_ms_p99": round(float(np.percentile(lat_ms, 99)), 3),
        "latency_samples": int(lat_ms.size),
        "latency_rejected": int(rejected_latency),
        "msgs_per_s": round(msgs_per_s, 1),
        "throughput_frames": int(count[0]),
        "throughput_rejected": int(throughput_rejected),
        "watchdog_ms": round(max(reaction_ms), 1),
        "watchdog_ms_median": round(statistics.median(reaction_ms), 1),
        "stop_ms": round(max(stop_ms), 1),
        "watchdog_target_ms": 150.0,
        "command_rate_hz": args.rate,
    }
    print("CAN link benchmark (virtual bus, carrier and ECU in separate threads)")
    print(f"  command -> ECU latency   median {figures['latency_ms_median']:.3f} ms, "
          f"p99 {figures['latency_ms_p99']:.3f} ms ({figures['latency_samples']} frames "
          f"at {args.rate:g} Hz, {rejected_latency} rejected)")
    print(f"  throughput               {figures['msgs_per_s']:.0f} TRACK_CMD/s "
          f"({count[0]} frames, {throughput_rejected} rejected)")
    print(f"  watchdog reaction        {figures['watchdog_ms']:.1f} ms worst, "
          f"{figures['watchdog_ms_median']:.1f} ms median of {args.trials} "
          f"(target <= 150 ms)")
    print(f"  to measured zero speed   {figures['stop_ms']:.1f} ms worst "
          f"(fault ramp from 0.5 m/s + actuator lag)")
    return figures
