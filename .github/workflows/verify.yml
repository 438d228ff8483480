# Example CI workflow: the tests, then the quick verification; the report is kept as an artifact.
# A failing requirement (jetcub exit 1) is reported but does not fail the job; a crash (>= 2) does.
name: verify
on: [push, pull_request]
jobs:
  verify:
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: system packages (Chromium for the report's browser test, a C compiler for the FMU shim)
        run: sudo apt-get update && sudo apt-get install -y --no-install-recommends chromium build-essential
      - name: tests
        run: make test
      - name: jetcub verify --quick
        run: |
          set +e
          .venv/bin/jetcub verify --quick --no-progress --out out/ci --junit out/ci/junit.xml
          rc=$?
          echo "jetcub verify exited with $rc"
          if [ "$rc" -ge 2 ]; then exit "$rc"; fi
      - uses: actions/upload-artifact@v4
        if: always()
        with:
          name: jetcub-report
          path: out/ci
