# Model approval on every change: copy to .github/workflows/model-approval.yml in the rig
# repository (with examples/approval/ or your own policy), and point HILSTAB_PIP_SPEC at
# the hilstab repository. The job is red when a check fails (exit 1) or the policy is
# bad (exit 2); the summary shows why, the JUnit report lists one test per check.
name: model approval

on:
  push:
  pull_request:

env:
  HILSTAB_PIP_SPEC: "hilstab @ git+https://github.com/your-org/hilstab.git@main"

jobs:
  approve:
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: Install hilstab
        run: python -m pip install "$HILSTAB_PIP_SPEC"
      - name: Approve the model
        run: |
          mkdir -p reports
          hilstab approve examples/approval/policy.toml --junit reports/approval.xml --markdown reports/approval.md
      - name: Summary
        if: always()
        run: cat reports/approval.md >> "$GITHUB_STEP_SUMMARY"
      - name: Upload the JUnit report
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: model-approval-junit
          path: reports/approval.xml
