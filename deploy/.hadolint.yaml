# hadolint settings for deploy/Dockerfile (deploy/ci.sh fails on any finding at or
# above "style"). No rules are ignored.
failure-threshold: style
trustedRegistries:
  - docker.io
