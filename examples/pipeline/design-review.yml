# A design-review pipeline for GitHub Actions: copy it to .github/workflows/
# of the repository that holds your designs (designs/*.yaml).
#
# Every pull request that touches a design checks all of them: each design's
# spec, and regressions against the baseline kept in designs/baseline.json
# (the JSON of an earlier passing check). Exit codes of `tolerance check`:
# 0 all pass, 1 a spec missed or a regression, 2 an invalid design file,
# 3 an internal error — the job fails on anything but 0.
#
# To (re)make the baseline after an accepted change:
#   tolerance check designs/*.yaml --json designs/baseline.json
name: design review

on:
  pull_request:
    paths: ["designs/**"]
  workflow_dispatch:

jobs:
  tolerance-check:
    runs-on: ubuntu-latest
    timeout-minutes: 60
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: Install the tolerance tool
        run: pip install robot-tolerance
      - name: Check every design against its spec and the baseline
        run: >
          tolerance check designs/*.yaml
          --baseline designs/baseline.json
          --json out/check.json
          --junit out/check.xml
          --markdown out/summary.md
          --quiet
      - name: Summary on the run's page
        if: always()
        run: test -f out/summary.md && cat out/summary.md >> "$GITHUB_STEP_SUMMARY" || true
      - name: Keep the results
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: tolerance-check
          path: out/
