# The two front-door commands (see README.md):
#   make run    set up, build and run the daemon on its embedded demo
#   make test   set up and run the whole test suite
# and for developers: make lint, make bench, make trials.

CARGO ?= cargo

.PHONY: setup build run test lint bench trials demo-follow package check-arm64

setup:
	@scripts/setup

build: setup
	$(CARGO) build --release --locked

run: build
	$(CARGO) run --release --locked -- run

test: setup
	# Two real recorded answers for the voice path's end-to-end test
	# (Debian packages' voice lines, cached; not needed to run nuni).
	scripts/real-answers
	$(CARGO) test --locked --all-targets --no-fail-fast

lint:
	$(CARGO) fmt --all -- --check
	# The house's shape (ARCHITECTURE.md, "Checked"): no import circle
	# between files or top modules; no file over 800 lines, no function
	# over 120.
	scripts/import-cycles
	scripts/house-sizes
	$(CARGO) clippy --locked --all-targets -- -D warnings
	# The shipped build alone (no `internals`): code nothing uses is an error.
	$(CARGO) clippy --locked --lib --bins -- -D warnings

bench: setup
	$(CARGO) bench --locked --bench controller

trials: build
	$(CARGO) run --release --locked -- trials

# The follow loop on the Tapo emulator with a simulated person (docs/camera.md,
# "Keeping the person in view"): the daemon's camera lines.
demo-follow: setup
	$(CARGO) test --locked --test camera -- --nocapture --exact follow::the_daemon_follows_a_walking_person_sweeps_when_they_leave_and_greets_them_back

# The Debian package for the Jetson (arm64, cross-built here; docs/operations.md,
# "Install as a service"), and its checks under qemu-user (scripts/check-arm64).
package:
	scripts/setup --cross
	scripts/package

check-arm64:
	scripts/setup --cross
	scripts/check-arm64
