"""Drives a UTM-30LX (our fake, bridged to loopback TCP) through hokuyolx as a third-party
host would, and prints what it read as one JSON object on stdout.

The Rust test hil-sim/tests/conformance.rs starts the fake and the bridge and judges the
values against the fake's scene; this script only records them. Usage: hokuyolx_peer.py PORT
"""

import json
import sys
import time

from hokuyolx import HokuyoLX
from hokuyolx.exceptions import HokuyoChecksumMismatch, HokuyoException, HokuyoStatusException


def connect(port):
    """hokuyolx on a UTM-30LX: no time sync (it needs the UST-only %ST), raw sensor stamps."""
    deadline = time.monotonic() + 5
    while True:
        try:
            return HokuyoLX(addr=("127.0.0.1", port), tsync=False,
                            convert_time=False, timeout=1)
        except ConnectionRefusedError:
            # The bridge is not listening yet.
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)


def status_of(call):
    """The status code hokuyolx raised for `call`, or None when it succeeded."""
    try:
        call()
    except HokuyoStatusException as e:
        return e.code
    return None


def ints(values):
    return [int(v) for v in values]


def standby(laser):
    """QT, sent again when its reply went missing: hokuyolx frames a reply by reading 512-byte
    chunks until one ends in LF LF, so a scan still in flight and the QT reply arriving in one
    chunk read as a single reply with the scan's header, and the QT reply is thrown away."""
    for attempt in range(3):
        try:
            laser.standby()
            return attempt
        except HokuyoException as e:
            if attempt == 2 or str(e) != "Connection timeout":
                raise
    return 0


def merged(error):
    """Whether hokuyolx 0.9.0 raised for two replies it read as one: their separating empty
    line then fails the sum check as an empty data block. A bad sum on real data does not."""
    return isinstance(error, HokuyoChecksumMismatch) and str(error).startswith(
        "For message  sum mismatch")


def stream(laser, start, count, restarts, endless=False):
    """The first `count` scans of the stream `start()` opens (an iter_* generator), stopped with
    QT when `endless`. The same framing garbles two scans that reach hokuyolx in one chunk, as
    they do when a loaded host reads late (a real sensor's scans would too); such a stream is
    stopped and started again, and counted in `restarts`. Any other error is fatal."""
    attempts = 6
    for attempt in range(attempts):
        scans = []
        try:
            for scan, stamp, pending in start():
                if scan.ndim == 2:
                    rec = {"ranges": ints(scan[:, 0]), "intensities": ints(scan[:, 1])}
                else:
                    rec = {"ranges": ints(scan)}
                rec.update(timestamp=int(stamp), pending=int(pending))
                scans.append(rec)
                if len(scans) == count:
                    break
            if endless:
                restarts["qt"] += standby(laser)
            return scans
        except HokuyoException as e:
            if attempt == attempts - 1 or not merged(e):
                raise
            restarts["stream"] += 1
            restarts["qt"] += standby(laser)
    return []


def main():
    laser = connect(int(sys.argv[1]))
    out = {}
    out["attributes"] = {
        "dmin": laser.dmin, "dmax": laser.dmax, "ares": laser.ares,
        "amin": laser.amin, "amax": laser.amax, "aforw": laser.aforw,
        "scan_freq": laser.scan_freq, "model": laser.model,
    }
    out["version"] = laser.version()
    out["parameters"] = laser.sensor_parameters()
    out["state"] = laser.sensor_state()
    # The constructor already lit the laser.
    out["activate_again"] = list(laser.activate())

    stamp, scan = laser.get_dist()
    out["gd"] = {"timestamp": int(stamp), "ranges": ints(scan)}
    stamp, scan = laser.get_intens()
    out["ge"] = {"timestamp": int(stamp), "ranges": ints(scan[:, 0]),
                 "intensities": ints(scan[:, 1])}
    stamp, scan = laser.get_dist(start=180, end=900, grouping=3)
    out["gd_cluster"] = {"ranges": ints(scan)}
    # hokuyolx's own angles next to the distances it kept (DMIN..DMAX).
    stamp, pairs = laser.get_filtered_dist()
    out["gd_filtered"] = [[float(a), int(d)] for a, d in pairs]

    restarts = {"stream": 0, "qt": 0}
    out["md_counted"] = stream(laser, lambda: laser.iter_dist(scans=5), 5, restarts)
    out["md_skipping"] = stream(laser, lambda: laser.iter_dist(scans=3, skips=1), 3, restarts)
    out["me_counted"] = stream(laser, lambda: laser.iter_intens(scans=2), 2, restarts)
    out["md_endless"] = stream(laser, laser.iter_dist, 10, restarts, endless=True)
    out["restarts"] = restarts

    # UST-only commands: a UTM-30LX does not know them, which is why tsync=False.
    out["laser_state_status"] = status_of(laser.laser_state)
    out["time_sync_status"] = status_of(laser.time_sync)

    code, _ = laser.tsync_enter()
    sensor, host = [], []
    for _ in range(5):
        before = time.monotonic() * 1000.0
        sensor.append(int(laser.tsync_get()))
        # The sensor read its clock between these two host times (ms).
        host.append([before, time.monotonic() * 1000.0])
        time.sleep(0.02)
    out["tsync"] = {"enter": code, "sensor_ms": sensor, "host_ms": host,
                    "exit": laser.tsync_exit()[0], "exit_again": laser.tsync_exit()[0]}

    status, _ = laser._send_req("QT", string="conformance 1")
    out["tagged_qt_status"] = status
    laser.reset()
    laser.tsync_enter()
    out["timer_after_reset"] = int(laser.tsync_get())
    laser.tsync_exit()
    laser.partial_reset()

    laser.activate()
    out["bad_end_status"] = status_of(lambda: laser.get_dist(end=1081))
    out["end_before_start_status"] = status_of(lambda: laser.get_dist(start=600, end=500))
    # Raises unless the two RBs get 01 and then 00.
    laser.reboot()
    out["gd_after_reboot_status"] = status_of(laser.get_dist)
    laser.close()
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
