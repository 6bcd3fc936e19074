# Model approval on every change: include in .gitlab-ci.yml of the rig repository (with
# examples/approval/ or your own policy), and point HILSTAB_PIP_SPEC at the hilstab
# repository. The job fails when a check fails (exit 1) or the policy is bad (exit 2);
# GitLab shows the JUnit report (one test per check) in the merge request.
approve-model:
  image: python:3.11
  variables:
    HILSTAB_PIP_SPEC: "hilstab @ git+https://gitlab.com/your-group/hilstab.git@main"
  script:
    - python -m pip install "$HILSTAB_PIP_SPEC"
    - mkdir -p reports
    - hilstab approve examples/approval/policy.toml --junit reports/approval.xml --markdown reports/approval.md
  artifacts:
    when: always
    paths:
      - reports/
    reports:
      junit: reports/approval.xml
