# The two commands a newcomer types: `make demo` and `make test`; `make check` while working.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed

.PHONY: demo paper check test lint bench clean system-deps sdk-examples test-lerobot

$(STAMP): pyproject.toml
	test -d $(VENV) || $(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/myoarm demo --out out/demo

paper: $(STAMP)
	$(BIN)/myoarm paper --out out/paper

LINT := $(BIN)/ruff check host sim bench firmware_profiles configs tests

# The fast tier (≈ 1 min): ruff and every test but the real-time end-to-end ones (the emulator
# as a child process on a pty, `myoarm live`, wall-clock timing) and the long `slow` runs.
check: $(STAMP)
	$(LINT)
	$(BIN)/python -m pytest -q -n 2 -m "not realtime and not slow"

# Everything (CI runs this): ruff and the whole suite, real-time and slow tests included. The
# tests off the wall clock on two workers; the real-time ones (the emulator on a pty, live runs,
# the docs' examples) two at a time, as they mostly wait on the wire and the clock; the few
# that measure time or CPU (marker timing) last, alone.
test: $(STAMP)
	$(LINT)
	$(BIN)/python -m pytest -n 2 -m "not realtime" --durations=15
	$(BIN)/python -m pytest -n 2 -m "realtime and not timing" --durations=15
	$(BIN)/python -m pytest -m timing --durations=15

# LeRobot's own Koch follower code against the emulated Koch arm (tests/test_lerobot_koch.py),
# in a venv of its own: the `lerobot` extra brings torch (several GB).
LEROBOT_VENV  := .venv-lerobot
LEROBOT_STAMP := $(LEROBOT_VENV)/.installed
$(LEROBOT_STAMP): pyproject.toml
	test -d $(LEROBOT_VENV) || $(PY) -m venv $(LEROBOT_VENV)
	$(LEROBOT_VENV)/bin/pip install --quiet --upgrade pip
	$(LEROBOT_VENV)/bin/pip install --quiet -e '.[test,lerobot]'
	touch $(LEROBOT_STAMP)

test-lerobot: $(LEROBOT_STAMP)
	MYOARM_LEROBOT_REQUIRED=1 $(LEROBOT_VENV)/bin/python -m pytest -q -rs \
		tests/test_lerobot_koch.py tests/test_lerobot_calibration.py

# ROBOTIS' own Protocol 2.0 examples against bare emulated servos; SDK= a DynamixelSDK checkout.
sdk-examples: $(STAMP)
	$(BIN)/python tests/sdk_examples.py $(SDK)

bench: $(STAMP)
	$(BIN)/myoarm bench estimator

# Debian packages the renderer needs: Mesa's EGL and llvmpipe (offscreen frames), Xvfb and the
# X/GLX libraries glfw loads (the real-window test). A no-op when all are present; needs root.
SYSTEM_PACKAGES := libegl1 libegl-mesa0 libgl1-mesa-dri libgl1 libglx-mesa0 xvfb \
	libx11-6 libxrandr2 libxinerama1 libxcursor1 libxi6
system-deps:
	@if command -v Xvfb >/dev/null && ldconfig -p | grep -q 'libEGL.so.1' \
		&& ls /usr/lib/*/dri/swrast_dri.so >/dev/null 2>&1; then \
		echo "system packages: present"; \
	else \
		apt-get update -qq && apt-get install -y -qq $(SYSTEM_PACKAGES); \
	fi

clean:  # also numba's on-disk caches (host/__pycache__/numba-*, and any from before them)
	rm -rf out .pytest_cache host/__pycache__/numba-*
	find host sim bench -name '*.nbi' -delete -o -name '*.nbc' -delete
