# navd: make demo | make test | make test-fast | make lint | make bench | make install | make uninstall
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-fast lint unit bench clean install uninstall

# (re)create the venv when it is missing or older than pyproject.toml
$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,tools,calibrate,ais,fast]'
	@# MAVProxy, the MAVLink router of tests/e2e/test_ardusub.py: without its declared
	@# dependencies (opencv, vtk, matplotlib: its GUI modules, ~1.3 GB); routing headless
	@# needs only pymavlink and pyserial, which navd itself depends on
	$(BIN)/python -m pip install --quiet --no-deps 'MAVProxy==1.8.75'
	@touch $(STAMP)

demo: $(STAMP)
	$(BIN)/navd demo

lint: $(STAMP)
	$(BIN)/ruff check navd drivers tests bench
	$(BIN)/mypy

# every test, in three runs. 1: the unit and property tests and the untimed e2e tests
# (the CLI on files, a build, a browser on a page) on both cores (pytest-xdist). 2: the
# timed e2e tests (a daemon fed live, asserts on time against a control taken beside
# them) two at a time, nothing CPU-bound beside them: they mostly wait on real time (a 5 ms
# sleep loop's p99 lateness measured beside them: 0.3-1.6 ms, 1.1 ms with them run one at
# a time; 8.4 ms with the unit tests beside them, so those never share a run). 3: the e2e
# tests that unplug a pty under its reader, one at a time and alone (marker alone: the
# freed /dev/pts number goes to the next pty made anywhere, and the reader would open
# another test's). All three always run; any failing fails the target. Bytecode is
# written even where the environment says not to (PYTHONDONTWRITEBYTECODE, set on the CI
# machine): pytest's rewritten test modules are then compiled once, not in each worker
# and run (~6 s a collection), and the e2e tests' navd subprocesses import navd compiled
unit: $(STAMP)
	s=0; export PYTHONDONTWRITEBYTECODE=; \
	$(BIN)/python -m pytest -q -m "(not e2e or untimed) and not alone" -n 2 --dist loadscope \
	  || s=1; \
	$(BIN)/python -m pytest -q -m "e2e and not untimed and not alone" -n 2 || s=1; \
	$(BIN)/python -m pytest -q -m alone || s=1; \
	exit $$s

test: lint unit

# the edit-test loop: the unit and property tests (no e2e subprocesses, ptys, sockets), on
# every core (pytest-xdist); CI runs `make test`, the whole suite
test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not e2e" -n auto --dist loadscope

# every script that prints a figure the README quotes (bench/dolfyn_golden.py makes test
# oracles in its own venv; bench/_rig.py is a helper)
BENCHES := bench_drivers geodesy_speed flat_vs_ecef seawater_vs_gsw bench_simulate \
	accuracy sensor_sets replay timer_jitter wakeup_cost latency load memory fuzz faults \
	status_size calibrate loop_floor vertical_scale real_dive perfect_transit

bench: $(STAMP)
	@for b in $(BENCHES); do echo "== bench/$$b.py"; $(BIN)/python bench/$$b.py || exit 1; done

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .mypy_cache .ruff_cache

# ---- on the vehicle: README.md, "Install on the vehicle" -----------------------------
# make install [PREFIX=/opt/navd] [DESTDIR=/staging]: a virtual environment of the system's
# Python under PREFIX with navd in it, navd on PATH, the systemd unit and the navd user,
# the udev rules and config examples, the docs, what the installed commands read (the
# demo capture, the simulator's scenarios: PREFIX/share/navd, navd/bundled.py), the
# optional libraries of EXTRAS (default tools,ais,fast: matplotlib for --plot, tqdm for
# --progress, pyais for an NMEA target's AIS report, uvloop for the daemon's event loop; EXTRAS= for none), and /etc/navd/navd.yaml from config/navd.yaml only if there is none.
# make uninstall removes what install wrote and keeps /etc/navd (the config),
# /var/lib/navd (the captures) and the navd user.
PREFIX ?= /opt/navd
EXTRAS ?= tools,ais,fast
DESTDIR ?=
SYSTEM_PYTHON ?= /usr/bin/python3
BINDIR ?= /usr/local/bin
UNITDIR ?= /usr/local/lib/systemd/system
SYSUSERSDIR ?= /usr/local/lib/sysusers.d
CONFDIR ?= /etc/navd
DOCDIR = $(PREFIX)/share/doc/navd
SHAREDIR = $(PREFIX)/share/navd
# written by install: uninstall removes PREFIX only where it finds it
MARKER = $(SHAREDIR)/installed-by-make-install
D = $(DESTDIR)
# systemctl only on a running systemd and a real root (not a DESTDIR staging tree)
SYSTEMD_RUNNING = test -z "$(DESTDIR)" -a -d /run/systemd/system

install:
	@test -x $(SYSTEM_PYTHON) || { echo "make install: no $(SYSTEM_PYTHON): apt-get install -y python3-venv"; exit 1; }
	@if [ -e $(D)$(PREFIX) ] && [ -n "$$(ls -A $(D)$(PREFIX))" ] && [ ! -e $(D)$(MARKER) ]; then \
	  echo "make install: $(D)$(PREFIX) exists and is not a navd installation; choose another PREFIX"; exit 1; fi
	$(SYSTEM_PYTHON) -m venv $(D)$(PREFIX)
	$(D)$(PREFIX)/bin/python -m pip install --quiet --disable-pip-version-check ".$(if $(EXTRAS),[$(EXTRAS)])"
	@# a staged venv must name its final path in its scripts (#!, activate)
	@if [ -n "$(DESTDIR)" ]; then grep -rlI -- "$(D)$(PREFIX)" $(D)$(PREFIX)/bin | \
	  xargs -r sed -i "s|$(D)$(PREFIX)|$(PREFIX)|g"; fi
	install -d $(D)$(BINDIR)
	ln -sfn $(PREFIX)/bin/navd $(D)$(BINDIR)/navd
	install -d $(D)$(UNITDIR) $(D)$(SYSUSERSDIR) $(D)$(DOCDIR) $(D)$(SHAREDIR)/examples
	sed "s|/opt/navd|$(PREFIX)|g" systemd/navd.service > $(D)$(UNITDIR)/navd.service
	chmod 0644 $(D)$(UNITDIR)/navd.service
	install -m 0644 systemd/navd.sysusers $(D)$(SYSUSERSDIR)/navd.conf
	install -m 0644 systemd/99-navd.rules $(D)$(SHAREDIR)/99-navd.rules
	install -m 0644 config/navd.yaml config/examples/*.yaml $(D)$(SHAREDIR)/examples/
	install -m 0644 README.md docs/*.md $(D)$(DOCDIR)/
	install -d $(D)$(SHAREDIR)/demo $(D)$(SHAREDIR)/scenarios
	install -m 0644 fixtures/sim/demo/* $(D)$(SHAREDIR)/demo/
	install -m 0644 config/scenarios/*.yaml $(D)$(SHAREDIR)/scenarios/
	@if [ -e $(D)$(CONFDIR)/navd.yaml ]; then echo "kept $(D)$(CONFDIR)/navd.yaml"; else \
	  install -D -m 0644 config/navd.yaml $(D)$(CONFDIR)/navd.yaml && \
	  echo "installed $(D)$(CONFDIR)/navd.yaml: name your ports in it"; fi
	@echo "$(PREFIX)" > $(D)$(MARKER)
	@if [ -z "$(DESTDIR)" ] && command -v systemd-sysusers >/dev/null; then \
	  systemd-sysusers $(SYSUSERSDIR)/navd.conf; fi
	@if $(SYSTEMD_RUNNING); then systemctl daemon-reload; fi
	@echo "navd installed in $(D)$(PREFIX); $(BINDIR)/navd; unit $(UNITDIR)/navd.service"

uninstall:
	@if $(SYSTEMD_RUNNING) && systemctl is-enabled --quiet navd 2>/dev/null; then \
	  systemctl disable --now navd; fi
	@if [ -e $(D)$(PREFIX) ] && [ ! -e $(D)$(MARKER) ]; then \
	  echo "make uninstall: $(D)$(PREFIX) was not made by make install; not removing it"; exit 1; fi
	rm -rf $(D)$(PREFIX)
	rm -f $(D)$(BINDIR)/navd $(D)$(UNITDIR)/navd.service $(D)$(SYSUSERSDIR)/navd.conf
	@if $(SYSTEMD_RUNNING); then systemctl daemon-reload; fi
	@echo "kept $(D)$(CONFDIR) (the config), $(D)/var/lib/navd (the captures) and the navd user"
