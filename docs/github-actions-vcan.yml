# Example GitHub Actions workflow: tests that need a real SocketCAN vcan0, on a hosted runner whose
# kernel has no vcan (python-can issue #1479). See docs/ci-vcan.md.
#
# Only the commands this project's own CI runs are used here: tools/vm-deps.sh, the project's
# install, `pytest tests/e2e/test_vm.py` on the host and `hil vm -- pytest ...` in the guest.
# The job runs in a Debian 12 container as root, as our CI machine does: the kernel that the
# guest boots is Debian's linux-image-amd64 package (installed as files; the runner's own kernel is
# never used), and no KVM is needed (QEMU emulates the CPU).
#
# Copy to .github/workflows/vcan.yml in your repository.
name: vcan

on:
  push:
  pull_request:

jobs:
  vcan:
    runs-on: ubuntu-latest
    container: debian:bookworm
    timeout-minutes: 30
    steps:
      - name: Tools for checkout and Python
        run: |
          apt-get update -qq
          apt-get install -y -qq --no-install-recommends git ca-certificates python3 python3-venv

      - uses: actions/checkout@v4

      - name: QEMU, a Debian kernel, busybox, can-utils
        run: bash tools/vm-deps.sh

      - name: Install the project
        run: |
          python3 -m venv .venv
          .venv/bin/pip install -q -e '.[test]'

      - name: hil vm itself (boots a few guests)
        run: .venv/bin/pytest -q tests/e2e/test_vm.py

      - name: Tests that need vcan0, inside the guest
        run: |
          mkdir -p results
          .venv/bin/hil vm --timeout 1500 --out results -- \
            .venv/bin/pytest -q -m vcan --junitxml=results/junit-vcan.xml

      - name: Keep the results
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: vcan-results
          path: results/
