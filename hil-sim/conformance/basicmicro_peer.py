"""Drives a RoboClaw (our fake, on a pseudo-terminal) through the vendor's basicmicro client,
and prints what it read, with host times, as one JSON object on stdout.

The Rust test hil-sim/tests/conformance.rs starts the fake and judges the values against its
motor model; this script only records them. Usage: basicmicro_peer.py PORT_PATH
"""

import json
import sys
import time

from basicmicro import Basicmicro

ADDRESS = 0x80


def timed(call):
    """[host seconds before the call, after it, *result]: the controller answered in between."""
    before = time.monotonic()
    result = call()
    after = time.monotonic()
    return [before, after, *(result if isinstance(result, tuple) else (result,))]


def speeds(dev):
    return [list(dev.ReadSpeedM1(ADDRESS)), list(dev.ReadSpeedM2(ADDRESS))]


def encoder_samples(dev, count, period):
    samples = []
    for _ in range(count):
        samples.append(timed(lambda: dev.GetEncoders(ADDRESS)))
        time.sleep(period)
    return samples


def main():
    dev = Basicmicro(sys.argv[1], 115200)
    out = {"open": dev.Open()}
    out["version"] = list(dev.ReadVersion(ADDRESS))
    out["battery"] = list(dev.ReadMainBatteryVoltage(ADDRESS))
    out["error"] = list(dev.ReadError(ADDRESS))
    out["reset"] = dev.ResetEncoders(ADDRESS)
    out["after_reset"] = list(dev.GetEncoders(ADDRESS))

    # Both wheels at once, one backwards; time for the default ramp.
    out["speed_m1m2"] = dev.SpeedM1M2(ADDRESS, 1000, -500)
    time.sleep(0.3)
    out["speeds_m1m2"] = speeds(dev)
    out["encoders_m1m2"] = encoder_samples(dev, 6, 0.08)
    out["enc_m1"] = list(dev.ReadEncM1(ADDRESS))
    out["enc_m2"] = list(dev.ReadEncM2(ADDRESS))

    # One wheel at a time.
    out["speed_single"] = [dev.SpeedM1(ADDRESS, 2000), dev.SpeedM2(ADDRESS, 0)]
    time.sleep(0.3)
    out["speeds_single"] = speeds(dev)
    out["encoders_single"] = encoder_samples(dev, 4, 0.08)

    # A commanded ramp: M1 2000 -> -1000, M2 0 -> 1000 at 2000 pulses/s^2.
    out["speed_accel"] = timed(lambda: dev.SpeedAccelM1M2(ADDRESS, 2000, -1000, 1000))
    ramp = []
    for _ in range(8):
        ramp.append([timed(lambda: dev.ReadSpeedM1(ADDRESS)),
                     timed(lambda: dev.ReadSpeedM2(ADDRESS))])
        time.sleep(0.04)
    out["ramp"] = ramp

    out["duty"] = dev.DutyM1M2(ADDRESS, 16384, -8192)
    time.sleep(0.4)
    out["speeds_duty"] = speeds(dev)

    # The serial timeout: silence longer than it stops both motors.
    out["set_timeout"] = dev.SetTimeout(ADDRESS, 1.0)
    dev.SpeedM1M2(ADDRESS, 1500, 1500)
    # Down from the duty speed at the default deceleration, within the timeout.
    time.sleep(0.25)
    out["speeds_before_silence"] = speeds(dev)
    time.sleep(1.6)
    out["speeds_after_silence"] = speeds(dev)
    dev.SpeedM1M2(ADDRESS, 0, 0)
    # Off again, so the controller does not time out once more after this script.
    dev.SetTimeout(ADDRESS, 0)
    dev.close()
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
