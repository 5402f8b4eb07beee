# mvrender: `make demo` renders the bundled demo, `make test` runs the test suite.
# Both set everything up first (idempotent: a second run installs nothing).
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
LLVM_STAMP := $(VENV)/.llvm
BLENDER_STAMP := $(VENV)/.blender
VALIDATOR_STAMP := $(VENV)/.gltf-validator
CHROMIUM_STAMP := $(VENV)/.chromium
FLUID_STAMP := $(VENV)/.fluidsynth
WEIGHTS := mvrender/transcribe/network.npz

.PHONY: setup demo test test-fast lint golden pictures clean

setup: $(STAMP) $(LLVM_STAMP) $(BLENDER_STAMP) $(VALIDATOR_STAMP) $(CHROMIUM_STAMP) $(FLUID_STAMP) $(WEIGHTS)

$(VENV)/bin/python:
	python3 -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip

$(STAMP): pyproject.toml | $(VENV)/bin/python
	$(VENV)/bin/pip install -q -e '.[test,ray,export]'
	touch $@

# drjit's LLVM backend needs libLLVM >= 16 (Debian 12 ships 15): install libllvm19 when missing.
$(LLVM_STAMP): | $(VENV)/bin/python
	@bash .ci/ensure-llvm
	touch $@

# FluidSynth and Debian's soundfonts: the transcription tests' audio (Groove MIDI performances through
# fluid-soundfont-gm) and the other kits the transcriber is trained on.
$(FLUID_STAMP): .ci/ensure-fluidsynth | $(VENV)/bin/python
	@bash .ci/ensure-fluidsynth
	touch $@

# The transcriber's onset networks, trained here on drum parts the tool makes up, played through those
# other soundfonts (about 5 minutes on 2 cores); made, never committed. A change to the network, its
# features or its training trains them again.
$(WEIGHTS): tools/train_transcriber.py tests/transcribe/groove.py mvrender/transcribe/network.py \
		mvrender/transcribe/spectrum.py | $(STAMP) $(FLUID_STAMP)
	$(PY) tools/train_transcriber.py --out $@

# The studio's browser tests: Debian's Chromium (playwright drives it; it downloads no browser of its own).
$(CHROMIUM_STAMP): .ci/ensure-chromium | $(VENV)/bin/python
	@bash .ci/ensure-chromium
	touch $@

# The export tests' real clients: Blender (bpy, in a venv of its own: it pins numpy < 2) and the Khronos
# glTF validator (npm).
$(BLENDER_STAMP): .ci/ensure-blender | $(VENV)/bin/python
	@bash .ci/ensure-blender $(VENV)/blender
	touch $@

$(VALIDATOR_STAMP): .ci/ensure-gltf-validator | $(VENV)/bin/python
	@bash .ci/ensure-gltf-validator $(VENV)/gltf-validator
	touch $@

demo: setup
	$(PY) -m mvrender demo

lint: setup
	$(VENV)/bin/ruff check mvrender tests bench tools

test: setup lint
	$(VENV)/bin/pytest -q

test-fast: setup
	$(VENV)/bin/pytest -q -m "not slow"

golden: setup
	$(VENV)/bin/pytest -q tests/golden --regen-golden

# the README's pictures, rendered here (not kept in the repository): docs/gallery/, the contact sheet and
# the motion-blur before/after (about 5 minutes on 2 cores)
pictures: setup
	$(PY) tools/gallery.py
	$(PY) tools/contact_sheet.py
	$(PY) tools/motion_blur.py

clean:
	rm -rf out .pytest_cache
