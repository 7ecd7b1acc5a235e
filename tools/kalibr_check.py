#!/usr/bin/env python3
"""Loads `gyrobridge allan --kalibr` output as Kalibr does: PyYAML's safe_load, then the
checks of Kalibr's ImuParameters (kalibr_common/ConfigReader.py): every key present,
`rostopic` a string, `update_rate` and the four noise terms floats above zero (a value YAML
reads as a string, such as `0e0` or `1.5e-4`, fails Kalibr's `<= 0.0` comparison).

Two records: an MPU-6000 array over 1000 s (its noise density must be the largest of the
gyros' fitted ARW, within 1e-6 relative), and white noise only (its random walk cannot be
identified: the file and stderr must say so).

Usage: python3 tools/kalibr_check.py [path/to/gyrobridge]
"""
import json
import math
import os
import subprocess
import sys
import tempfile

import yaml

exe = sys.argv[1] if len(sys.argv) > 1 else "target/release/gyrobridge"

# The keys Kalibr's ImuParameters reads, with the type it checks or computes with.
KALIBR_KEYS = {
    "rostopic": str,
    "update_rate": float,
    "accelerometer_noise_density": float,
    "accelerometer_random_walk": float,
    "gyroscope_noise_density": float,
    "gyroscope_random_walk": float,
}


def kalibr_load(path):
    """The file as Kalibr's reader takes it; raises naming the first key it refuses."""
    with open(path) as f:
        data = yaml.safe_load(f)
    assert isinstance(data, dict), f"{path}: not a mapping"
    for key, kind in KALIBR_KEYS.items():
        assert key in data, f"{path}: Field '{key}' missing"
        value = data[key]
        assert isinstance(value, kind), f"{path}: {key} is {type(value).__name__} {value!r}"
        if kind is float:
            assert value > 0.0 and math.isfinite(value), f"{path}: invalid {key} {value}"
    return data


def analyse(d, preset, seconds):
    rec = os.path.join(d, f"{preset}.csv")
    out = os.path.join(d, f"{preset}.yaml")
    subprocess.run(
        [exe, "sim", "csv", "--preset", preset, "--seconds", str(seconds), "--output", rec],
        check=True,
        capture_output=True,
    )
    run = subprocess.run(
        [exe, "allan", rec, "--json", "--kalibr", out], check=True, capture_output=True, text=True
    )
    text = open(out).read()
    return kalibr_load(out), text, json.loads(run.stdout), run.stderr


with tempfile.TemporaryDirectory() as d:
    data, text, fit, err = analyse(d, "mpu6000", 1000)
    assert data["rostopic"] == "/imu0"
    assert abs(data["update_rate"] - 1000.0) < 1e-6, data["update_rate"]
    largest = max(g["noise_density_rad_s_sqrthz"] for g in fit["gyros"])
    assert abs(data["gyroscope_noise_density"] / largest - 1) < 1e-6, (data, largest)
    # The MPU-6000's ARW, 0.30 deg/sqrt(h), in rad/s/sqrt(Hz).
    truth = 0.30 / 60 * math.pi / 180
    assert abs(data["gyroscope_noise_density"] / truth - 1) < 0.1, data
    assert "accelerometer_noise_density" in err and "NOT MEASURED" in text, (err, text)
    print(f"kalibr: MPU-6000 imu.yaml loads as Kalibr reads it; noise density "
          f"{data['gyroscope_noise_density']:.4e} rad/s/sqrt(Hz) (truth {truth:.4e})")

    data, text, fit, err = analyse(d, "paper", 200)
    line = next(l for l in text.splitlines() if l.startswith("gyroscope_random_walk:"))
    assert "NOT IDENTIFIED" in line, line
    assert "gyroscope_random_walk" in err, err
    print(f"kalibr: white-noise imu.yaml loads; its random walk marked not identified "
          f"(bound {data['gyroscope_random_walk']:.3e})")
