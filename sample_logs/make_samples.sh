#!/usr/bin/env bash
# Regenerates the sample logs from the simulator (deterministic: same seed, same bytes).
set -euo pipefail
cd "$(dirname "$0")"
attlog simulate --scenario paper-flight --duration 120 --seed 0 \
    -o paper_flight.csv.gz --truth paper_flight_truth.csv.gz
# the same flight as a serial dump of the paper's board (raw ADC counts), lightly damaged
attlog simulate --scenario paper-flight --duration 120 --seed 0 --format bin \
    --faults "loss=1e-5,flips=1e-6" -o flight.bin
