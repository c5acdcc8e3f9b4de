# lmsel developer commands. Everything runs inside $(VENV), made by `make install`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
LMSEL := $(VENV)/bin/lmsel
JOBS ?= 2

.PHONY: install test lint format run baselines bench bench-episode bench-update \
	bench-qfunction bench-training bench-selector bench-compression-fit clean \
	reference-policy export test-firmware bench-engines arm-toolchain test-firmware-arm \
	size-report instruction-counts mrclam-policy realdata realdata-diagnosis realdata-fit \
	realdata-horizons realdata-loro reproduce test-firmware-package \
	bench-gym bench-rl

install:  ## create the virtual environment and install lmsel with its dev tools
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[dev]"

test:  ## the default test run (CI runs exactly this)
	$(PY) -m pytest -n $(JOBS) --dist loadgroup -q

lint:  ## ruff lint and format check
	$(VENV)/bin/ruff check lmsel codegen tests benchmarks scripts
	$(VENV)/bin/ruff format --check lmsel codegen tests benchmarks scripts

format:
	$(VENV)/bin/ruff check --fix lmsel codegen tests benchmarks scripts
	$(VENV)/bin/ruff format lmsel codegen tests benchmarks scripts

run:  ## the main job on built-in defaults: the paper's single-goal experiments, quick (~70 s)
	$(LMSEL) reproduce --quick --out reproduce-quick --jobs $(JOBS)

reproduce:  ## the full reproduction, the reference result in results/reproduce (not retimed since issue 14)
	$(LMSEL) reproduce --out results/reproduce --jobs $(JOBS)

baselines:  ## the README's baseline tables: 1000 episodes per task, N=50, M=10
	$(LMSEL) evaluate --task single-goal --policy none,all,m-first,equidistant,random \
		--landmarks 50 --capacity 10 --episodes 1000 --seed 0 --jobs $(JOBS) --out results/baselines.json
	$(LMSEL) evaluate --task round-trip --policy none,all,m-first,equidistant,random \
		--landmarks 50 --capacity 10 --episodes 1000 --seed 0 --jobs $(JOBS) \
		--out results/baselines-round-trip.json

bench: bench-episode bench-update bench-qfunction bench-training

bench-episode:  ## median wall time of one single-goal episode, one core
	$(PY) benchmarks/bench_episode.py --episodes 300

bench-update:  ## observation-update cost against capacity, and filterpy's full-state UKF
	$(PY) benchmarks/bench_update.py

bench-qfunction:  ## Q-function query time at 100k points per action
	$(PY) benchmarks/bench_qfunction.py --points 100000 13000 | tee results/bench_qfunction.jsonl

bench-training:  ## training episodes/s per core, numpy and c side by side, and a command's fixed cost
	$(PY) benchmarks/bench_training.py

bench-compression-fit:  ## page faults and CPU of one network fit, plain vs in place, process vs Dask worker
	$(PY) benchmarks/bench_compression_fit.py | tee results/bench_compression_fit.jsonl

bench-selector:  ## per-decision cost and size, k-NN against its compression (needs `make reproduce`)
	$(PY) benchmarks/bench_selector.py \
		--knn results/reproduce/policies/single-goal/knn-4d-N50-M5/run-00 \
		--network results/reproduce/policies/single-goal/network-N50-M5/run-00.json \
		| tee results/bench_selector.json

clean:
	rm -rf build dist *.egg-info .pytest_cache .ruff_cache

reference-policy:  ## retrain the reference compressed policy shipped in lmsel/data (~1 min)
	$(LMSEL) train --task single-goal --features 4 --episodes 1000 --runs 1 --seed 0 \
		--out build/reference/knn --jobs 1 --quiet
	$(LMSEL) compress build/reference/knn --out build/reference/mlp --jobs 1
	cp build/reference/mlp/run-00.json lmsel/data/reference_policy.json

FIRMWARE_FLAGS := -std=c99 -ffp-contract=off -fno-fast-math -O2 -Wall -Wextra -Wpedantic \
	-Wdouble-promotion -Wfloat-conversion -Wshadow -Werror
FIRMWARE_EPISODES ?= 5
CC ?= cc

export:  ## generate the reference firmware (float, defaults) into build/firmware-float
	$(LMSEL) export --target c --scalar float --out build/firmware-float

test-firmware:  ## the export's check/replay.c on golden episodes, float and double, the real-data, a heuristic (random) and a replacing build
	@for scalar in float double; do \
		dir=build/firmware-$$scalar; rm -rf $$dir; \
		$(LMSEL) export --target c --scalar $$scalar --with-check --out $$dir || exit 1; \
		$(LMSEL) verify --scalar $$scalar --episodes $(FIRMWARE_EPISODES) --seed 0 \
			--golden $$dir/check/golden_vectors.c || exit 1; \
		$(CC) $(FIRMWARE_FLAGS) -I$$dir -I$$dir/check $$dir/check/replay.c $$dir/lmsel.c \
			$$dir/check/golden_vectors.c -lm -o $$dir/replay || exit 1; \
		$$dir/replay || exit 1; \
	done
	@dir=build/firmware-random; rm -rf $$dir; \
	$(LMSEL) export --target c --selector random --random-seed 1 --with-check --out $$dir || exit 1; \
	$(LMSEL) verify --selector random --random-seed 1 --episodes $(FIRMWARE_EPISODES) --seed 0 \
		--golden $$dir/check/golden_vectors.c || exit 1; \
	$(CC) $(FIRMWARE_FLAGS) -I$$dir -I$$dir/check $$dir/check/replay.c $$dir/lmsel.c \
		$$dir/check/golden_vectors.c -lm -o $$dir/replay || exit 1; \
	$$dir/replay || exit 1
	@dir=build/firmware-mrclam; \
	real="--config configs/mrclam-firmware-check.toml --policy lmsel/data/mrclam_policy.json \
		--task round-trip --capacity 5"; \
	rm -rf $$dir; $(LMSEL) export --target c $$real --with-check --out $$dir || exit 1; \
	$(LMSEL) verify --data tests/data/mrclam-excerpt $$real --segment-seconds 10 \
		--golden $$dir/check/golden_vectors.c || exit 1; \
	$(CC) $(FIRMWARE_FLAGS) -I$$dir -I$$dir/check $$dir/check/replay.c $$dir/lmsel.c \
		$$dir/check/golden_vectors.c -lm -o $$dir/replay || exit 1; \
	$$dir/replay || exit 1
	@dir=build/firmware-replacing; \
	replacing="--policy lmsel/data/replacing_policy.json --capacity 5"; \
	rm -rf $$dir; $(LMSEL) export --target c $$replacing --with-check --out $$dir || exit 1; \
	$(LMSEL) verify $$replacing --episodes $(FIRMWARE_EPISODES) --seed 0 \
		--golden $$dir/check/golden_vectors.c || exit 1; \
	$(CC) $(FIRMWARE_FLAGS) -I$$dir -I$$dir/check $$dir/check/replay.c $$dir/lmsel.c \
		$$dir/check/golden_vectors.c -lm -o $$dir/replay || exit 1; \
	$$dir/replay

bench-gym:  ## the cost of one lmsel.gym step (one decision) on numpy and c, greenlet vs thread
	$(PY) benchmarks/bench_gym.py --episodes 300 --numpy-episodes 30

bench-rl:  ## PPO and DQN vs the MC k-NN learner, reduced (needs lmsel[rl]; the full command is in the README)
	$(PY) benchmarks/bench_rl.py --budgets 100 300 1000 --seeds 3 --test-episodes 300 \
		--jobs $(JOBS) --out results/bench-rl

bench-engines:  ## episodes/s of the numpy, exact and c engines, side by side
	$(PY) benchmarks/bench_engines.py

ARM_PACKAGES := gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm
SUDO := $(shell [ "$$(id -u)" -ne 0 ] && echo sudo)

arm-toolchain:  ## install the Cortex-M cross compiler, newlib and QEMU (Debian) when missing
	@if ! command -v arm-none-eabi-gcc >/dev/null || ! command -v qemu-system-arm >/dev/null \
		|| [ ! -f "$$(arm-none-eabi-gcc -print-file-name=libc.a 2>/dev/null)" ]; then \
		echo "installing $(ARM_PACKAGES)"; \
		$(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive \
			$(SUDO) apt-get install -y -qq $(ARM_PACKAGES) >/dev/null; \
	fi
	@arm-none-eabi-gcc --version | head -1; qemu-system-arm --version | head -1

test-firmware-arm: arm-toolchain test-firmware  ## the golden vectors on Cortex-M4F (float) and M7 (double) under QEMU
	firmware/arm/run.sh build/firmware-float mps2-an386 -mcpu=cortex-m4 -mfpu=fpv4-sp-d16
	firmware/arm/run.sh build/firmware-double mps2-an500 -mcpu=cortex-m7 -mfpu=fpv5-d16
	firmware/arm/run.sh build/firmware-mrclam mps2-an386 -mcpu=cortex-m4 -mfpu=fpv4-sp-d16
	firmware/arm/run.sh build/firmware-random mps2-an386 -mcpu=cortex-m4 -mfpu=fpv4-sp-d16
	firmware/arm/run.sh build/firmware-replacing mps2-an386 -mcpu=cortex-m4 -mfpu=fpv4-sp-d16

PACKAGE_DIR := build/firmware-package
PACKAGE_WARNINGS := -Wall -Wextra -Wpedantic -Wdouble-promotion -Wfloat-conversion -Wshadow -Werror

test-firmware-package: arm-toolchain  ## the export's CMake package: host build + ctest (C and C++), install + find_package, Cortex-M4F cross build replayed under QEMU
	@dir=$(PACKAGE_DIR); rm -rf $$dir; here=$$(pwd); \
	$(LMSEL) export --with-check --out $$dir || exit 1; \
	echo "== CMake package, host"; \
	cmake -S $$dir -B $$dir/build-host -DCMAKE_C_FLAGS="$(PACKAGE_WARNINGS)" \
		-DCMAKE_CXX_FLAGS="-Wall -Wextra -Wpedantic -Werror" >/dev/null || exit 1; \
	cmake --build $$dir/build-host -j $(JOBS) || exit 1; \
	ctest --test-dir $$dir/build-host --output-on-failure || exit 1; \
	echo "== installed, found by a project of its own (find_package)"; \
	cmake --install $$dir/build-host --prefix $$dir/install >/dev/null || exit 1; \
	cmake -S firmware/cmake-consumer -B $$dir/build-consumer -DCMAKE_PREFIX_PATH=$$here/$$dir/install \
		-DLMSEL_EXAMPLE=$$here/$$dir/examples/robot.c >/dev/null || exit 1; \
	cmake --build $$dir/build-consumer || exit 1; \
	$$dir/build-consumer/consumer || exit 1; \
	echo "== CMake package, Cortex-M4F (arm-none-eabi toolchain file), replayed under QEMU"; \
	CFLAGS="$(PACKAGE_WARNINGS)" cmake -S $$dir -B $$dir/build-m4 \
		-DCMAKE_TOOLCHAIN_FILE=$$here/$$dir/cmake/arm-none-eabi.cmake \
		-DCMAKE_BUILD_TYPE=MinSizeRel >/dev/null || exit 1; \
	cmake --build $$dir/build-m4 || exit 1; \
	LMSEL_LIB=$$dir/build-m4/liblmsel.a firmware/arm/run.sh $$dir mps2-an386 \
		-mcpu=cortex-m4 -mfpu=fpv4-sp-d16

size-report: arm-toolchain  ## flash, RAM and QEMU stack high-water on the M4, float, -Os, M = 5, 10, 15
	$(PY) scripts/size_report.py --json results/size-report.json

instruction-counts:  ## callgrind instructions per step and per decision, M = 5 ... 160
	$(PY) scripts/instruction_counts.py --json results/instruction-counts.json

mrclam-policy:  ## the reference policy for the MRCLAM-matched simulation (round-trip, M=5, ~4 min)
	$(LMSEL) train --config configs/mrclam.toml --task round-trip --capacity 5 --features 4 \
		--episodes 1000 --runs 1 --seed 0 --out build/mrclam/knn --jobs 1 --quiet
	$(LMSEL) compress build/mrclam/knn --out build/mrclam/mlp --jobs 1
	cp build/mrclam/mlp/run-00.json lmsel/data/mrclam_policy.json

MRCLAM ?= ../shared/data/mrclam/Dataset7
REALDATA_POLICIES := none,all,m-first,equidistant,random,information-gain,spread,track-length,anticipatory,build/mrclam/knn,lmsel/data/mrclam_policy.json

HORIZON_POLICIES := none,all,m-first,equidistant,random,lmsel/data/mrclam_policy.json
realdata-horizons:  ## the README's horizon table: overlapping windows of 60-600 s, block tests, M = 3, 5 (M = 3 alone took 78 min on 2026-12-16)
	@mkdir -p results/realdata-horizons
	for m in 3 5; do \
		$(LMSEL) realdata --data $(MRCLAM) --capacity $$m --policy $(HORIZON_POLICIES) \
			--horizon 60,120,300,600 --stride 30,60,100,100 \
			--out results/realdata-horizons/M$$m.json --plot results/realdata-horizons \
			| tee results/realdata-horizons/M$$m.txt; \
	done

realdata-loro:  ## leave-one-robot-out: k-NN trained on four robots' logs, tested on the fifth, M = 3, 5; and the policy of all five (~33 min)
	$(PY) scripts/realdata_loro.py --data $(MRCLAM) --out results/realdata-loro --episodes 1000 --ship --jobs $(JOBS)

realdata-diagnosis:  ## why every landmark hurt on MRCLAM, against Vicon, and the filter's fit on robots 1-4 (~15 min alone)
	$(PY) scripts/diagnose_realdata.py --data $(MRCLAM) --train-robots 1,2,3,4 --out results/realdata-diagnosis

realdata-fit:  ## every policy, before and after the fit, at 60/120/180/300 s (the README's issue-16 table)
	@mkdir -p results/realdata-diagnosis/horizons
	for hm in 60:5 120:3 180:3 300:5; do h=$${hm%%:*}; m=$${hm##*:}; \
		for run in before:configs/mrclam.toml after:lmsel/data/mrclam.toml; do \
			$(LMSEL) realdata --data $(MRCLAM) --config $${run#*:} --segment-seconds $$h --capacity $$m \
				--policy none,all,m-first,equidistant,random,lmsel/data/mrclam_policy.json \
				--out results/realdata-diagnosis/horizons/$${run%%:*}-$${h}s.json; \
		done; \
	done

realdata:  ## the README's real-data table: every policy on the MRCLAM segments, M = 3, 5, 8 (~6 min; after mrclam-policy)
	@mkdir -p results/realdata
	for m in 3 5 8; do \
		$(LMSEL) realdata --data $(MRCLAM) --capacity $$m --policy $(REALDATA_POLICIES) \
			--out results/realdata/M$$m.json --plot results/realdata | tee results/realdata/M$$m.txt; \
	done
