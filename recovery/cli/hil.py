"""``ugv-recovery hil ugv``: run the simulated UGV ECU (and its plant) as its own process.

Examples::

    # real SocketCAN setup (see docs/can.md for vcan0)
    ugv-recovery hil ugv --interface socketcan --channel vcan0
    # no SocketCAN: serve the ECU's virtual bus over websockets on 127.0.0.1
    ugv-recovery hil ugv --interface virtual --channel ugv-recovery --serve 54701
    # the carrier then opens open_bus("remote", "ws://127.0.0.1:54701/")

The ECU runs in thread mode on the wall clock until ``--duration`` seconds have passed or the
process gets SIGINT/SIGTERM. When ready it prints one line ``READY <channel or url>`` on stdout.
"""

from __future__ import annotations

import argparse
import sys


def add_parser(sub: argparse._SubParsersAction, name: str, help_text: str
               ) -> argparse.ArgumentParser:
    parser = sub.add_parser(name, help=help_text, description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    targets = parser.add_subparsers(dest="hil_target", metavar="TARGET", required=True)
    ugv = targets.add_parser("ugv", help="simulated UGV ECU + crawler plant on a CAN bus")
    ugv.add_argument("--config", help="configuration file (default: shipped defaults)")
    ugv.add_argument("--interface", help="python-can interface (default: config can.interface)")
    ugv.add_argument("--channel", help="channel (default: config can.channel)")
    ugv.add_argument("--bitrate", type=int, help="bit/s (default: config can.bitrate)")
    ugv.add_argument("--serve", type=int, metavar="PORT",
                     help="also serve the bus over python-can-remote on this port (0: any)")
    ugv.add_argument("--host", default="127.0.0.1", help="address to serve on (127.0.0.1)")
    ugv.add_argument("--duration", type=float, default=0.0,
                     help="run this many seconds (0: until interrupted)")
    ugv.add_argument("--log", help="record all traffic to this file (.log/.asc/.blf)")
    ugv.add_argument("--terrain-noise", type=float, default=0.0,
                     help="std of the terrain slip noise per track (0: none)")
    ugv.add_argument("--seed", type=int, default=0, help="seed of the terrain noise")
    ugv.set_defaults(func=run)
    return parser


def run(args: argparse.Namespace) -> int:
    import logging
    import signal
    import threading

    from hil.bus import BusUnavailable, open_bus, serve_remote
    from hil.ecu import EcuParams, UgvEcu
    from hil.plant import CrawlerPlant, PlantParams
    from recovery.can.protocol import Protocol
    from recovery.config import ConfigError, load_config

    log = logging.getLogger("ugv-recovery.hil")
    try:
        config = load_config(args.config)
    except ConfigError as exc:
        print(f"ugv-recovery hil: {exc}", file=sys.stderr)
        return 2
    interface = args.interface or config.can.interface
    channel = args.channel or config.can.channel
    bitrate = args.bitrate or config.can.bitrate
    if args.duration < 0:
        print("ugv-recovery hil: --duration must be >= 0", file=sys.stderr)
        return 2
    try:
        bus = open_bus(interface, channel, bitrate)
    except (BusUnavailable, ValueError) as exc:
        print(f"ugv-recovery hil: {exc}", file=sys.stderr)
        return 1
    bridge = recorder = None
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        if args.serve is not None:
            if interface != "virtual":
                print("ugv-recovery hil: --serve needs --interface virtual", file=sys.stderr)
                return 2
            bridge = serve_remote(interface, channel, args.host, args.serve)
        if args.log:
            from recovery.offline.canlog import record
            recorder = record(interface, channel, args.log)
        plant = CrawlerPlant(PlantParams.from_config(config,
                                                     terrain_slip_sigma=args.terrain_noise),
                             seed=args.seed)
        ecu = UgvEcu(bus, plant, EcuParams.from_config(config), Protocol.from_config(config.can))
        ecu.start()
        where = bridge.url if bridge is not None else f"{interface}:{channel}"
        print(f"READY {where}", flush=True)
        log.info("simulated UGV ECU running on %s", where)
        stop.wait(args.duration if args.duration > 0 else None)
        ecu.close()
        s = ecu.stats()
        log.info("ECU stopped: accepted %s, rejected %s, watchdog trips %d, faults %r",
                 s.accepted, s.rejected, s.watchdog_trips, s.faults)
    finally:
        if recorder is not None:
            recorder.stop()
        if bridge is not None:
            bridge.close()
        bus.shutdown()
    return 0
