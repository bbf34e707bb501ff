# Two commands set everything up on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-$(shell cat pyproject.toml | cksum | cut -d' ' -f1)

# Debian packages the tests use as real counterparts (installed by `make test` when root),
# and the few the demo uses to render its song as audio and to open the interface offscreen
# (installed by `make demo` when root).
APT_PACKAGES := $(shell sed 's/\#.*//' .ci/apt-packages.txt 2>/dev/null)
DEMO_APT_PACKAGES := $(shell grep '\# *demo' .ci/apt-packages.txt 2>/dev/null | sed 's/\#.*//')

define apt_install
	@if [ "$$(id -u)" = 0 ] && [ -n "$(1)" ]; then \
	  missing=""; for p in $(1); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	  if [ -n "$$missing" ]; then echo "apt-get install:$$missing"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $$missing >/dev/null; fi; \
	fi
endef

.PHONY: demo test lint bench clean apt docs wheel-check

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	rm -f $(VENV)/.installed-*
	touch $@

demo: $(STAMP)
	$(call apt_install,$(DEMO_APT_PACKAGES))
	$(VENV)/bin/rehearse demo --out demo-out/

apt:
	$(call apt_install,$(APT_PACKAGES))

# Two workers, one test file each at a time (--dist loadfile): a file's tests share their fixtures and peers
# in one process, and the peers that are one per machine (jackd's server name) take a file lock.
test: $(STAMP) apt
	$(PY) -m ruff check rehearse tests bench
	$(PY) -m mypy  # the modules [tool.mypy] files lists (~35 s cold); that list grows to the whole package
	$(VENV)/bin/lint-imports --no-cache  # .importlinter: the layers of DESIGN.md, no import cycle, drivers apart
	$(PY) -m pytest -q -n 2 --dist loadfile --durations=25

# The API reference from the docstrings: the public layer (rehearse and its subpackages) as HTML in docs/api/
DOCS_STAMP := $(VENV)/.docs-$(shell cat pyproject.toml | cksum | cut -d' ' -f1)
API_MODULES := rehearse rehearse.music rehearse.motion rehearse.library rehearse.show rehearse.stage \
	rehearse.synth rehearse.cues rehearse.record rehearse.track

$(DOCS_STAMP): $(STAMP)
	$(PY) -m pip install -q -e '.[test,docs]'
	rm -f $(VENV)/.docs-*
	touch $@

docs: $(DOCS_STAMP)
	rm -rf docs/api
	$(PY) -W error::UserWarning -m pdoc --docformat restructuredtext -o docs/api $(API_MODULES)
	@echo "API reference: docs/api/index.html"

# The wheel built, installed non-editable in a fresh venv outside the checkout, and run there.
wheel-check: $(STAMP)
	PYTHON=$(PYTHON) .ci/wheel-check.sh

bench: $(STAMP)
	for b in bench/*.py; do $(PY) $$b || exit 1; done

# Mutated real inputs through every parser (tests/fuzz/run.py): the files (BVH, MIDI, TOML, show JSON, take logs as
# recovery reads them) and the wire formats (mocap OSC over UDP and TCP, the BVH broadcast text and binary, one
# datagram to `cues run --control`): crashes, hangs and memory per input counted, failing inputs saved to
# tests/fuzz/crashes/ (replayed by the suite). Exit 1 if any. One parser or a few: FUZZ_PARSERS=takelog,osc
FUZZ_PARSERS ?= bvh,midi,toml,show,takelog,osc,bvhstream,control
# the budget is shared equally by the parsers: 100,000 inputs of each took 2,000-4,000 s apiece on a shared core
FUZZ_SECONDS ?= 21600
FUZZ_INPUTS  ?= 100000
.PHONY: fuzz
fuzz: $(STAMP)
	$(PY) -m tests.fuzz.run --seconds $(FUZZ_SECONDS) --per-parser $(FUZZ_INPUTS) --parsers $(FUZZ_PARSERS)

clean:
	rm -rf $(VENV) demo-out test-output docs/api .pytest_cache .hypothesis
