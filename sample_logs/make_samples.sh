#!/usr/bin/env bash
# Regenerate the bundled sample logs: one simulated flight (seed 1, 300 s, 10 Hz baro, 2 Hz GPS,
# a GPS outage from 150 s to 190 s) written in every supported container. Deterministic: the
# same command gives the same data (tests/test_sample_logs.py checks it).
set -euo pipefail
cd "$(dirname "$0")"
common=(--duration-s 300 --baro-rate-hz 10 --gps-rate-hz 2 --outage 150:190 --seed 1 --force)
zsb-replay simulate -o flight.mcap --format mcap "${common[@]}"
zsb-replay simulate -o flight_ros1.mcap --format mcap-ros1 "${common[@]}"
zsb-replay simulate -o flight.bag --format ros1 "${common[@]}"
zsb-replay simulate -o flight_ros2 --format ros2 "${common[@]}"
zsb-replay simulate -o flight_ros2_mcap --format ros2-mcap "${common[@]}"
zsb-replay simulate -o flight.csv --format csv "${common[@]}"
