#!/usr/bin/env bash
# The browser tests need Debian's Chromium; install it when we may (root with apt-get), else say why
# not: the browser tests then skip with that reason, they never pass silently.
set -u
if [ -x /usr/bin/chromium ]; then exit 0; fi
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
  echo "installing Debian's chromium for the browser tests (apt-get)..."
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) \
    || echo "could not install chromium: the browser tests will be skipped"
else
  echo "chromium is not installed and cannot be installed here (needs root and apt-get): browser tests will be skipped"
fi
exit 0
