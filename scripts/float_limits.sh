#!/bin/bash
# How long the exported float example holds: results/float-limits.txt (README, Firmware).
#
#     bash scripts/float_limits.sh > results/float-limits.txt    # about 2 minutes
#
# Each case exports the reference policy in float with a small config, runs the exported
# examples/robot.c (a slow circle among 12 markers, 20 Hz) for more periods than its 1200,
# and prints the first failed lmsel_observe call, if any, and the example's summary line.
set -euo pipefail
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

case_() { # NAME PERIODS TOML-LINE...
    local name=$1 periods=$2
    shift 2
    printf '%s\n' "$@" > "$work/$name.toml"
    lmsel export --target c --config "$work/$name.toml" --out "$work/$name" > /dev/null
    sed "s/#define PERIODS 1200/#define PERIODS $periods/" "$work/$name/examples/robot.c" \
        > "$work/$name/robot_long.c"
    # report the first failed lmsel_observe call, and its period
    sed -i 's/if (lmsel_observe(&state, count, ids, ranges, bearings, goal, 1, NULL, NULL, &out)/int st_ = lmsel_observe(\&state, count, ids, ranges, bearings, goal, 1, NULL, NULL, \&out); { static int per = 0, shown = 0; ++per; if (st_ \&\& !shown++) printf("first failure at period %d: status %d\\n", per, st_);} if (st_/' \
        "$work/$name/robot_long.c"
    gcc -std=c99 -O2 -I"$work/$name" "$work/$name/robot_long.c" "$work/$name/lmsel.c" -lm \
        -o "$work/$name/robot"
    echo "== $name ($periods periods; config: $*)"
    "$work/$name/robot" || true  # exit 1: failed calls, which is what is measured
}

echo "# scripts/float_limits.sh, lmsel $(python -c 'import lmsel; print(lmsel.__version__)')"
case_ default 1000000 ""
case_ range-and-bearing-1e-4 1200 "[sensor]" "range_noise = 1e-4" "bearing_noise = 1e-4"
case_ range-1e-4 1200 "[sensor]" "range_noise = 1e-4"
case_ range-3e-4 1200 "[sensor]" "range_noise = 3e-4"
case_ range-1e-3 1200 "[sensor]" "range_noise = 1e-3"
case_ default-walk 1000000 "[filter]" "landmark_noise = 1e-4"
case_ range-and-bearing-1e-4-walk 100000 "[sensor]" "range_noise = 1e-4" \
    "bearing_noise = 1e-4" "[filter]" "landmark_noise = 1e-4"
