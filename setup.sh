#!/usr/bin/env bash
# Set up alight on a fresh machine: system LLVM for Mitsuba's fast CPU variants,
# a virtual environment in .venv, and the package with its pinned dependencies.
# Safe to re-run. Usage: bash setup.sh [--slow]
#   --slow: also what the slow tests need (Debian's chromium, for the campaign report's
#           headless screenshot test).
set -euo pipefail
cd "$(dirname "$0")"
SLOW=0
for arg in "$@"; do
    case "$arg" in
        --slow) SLOW=1 ;;
        *) echo "setup: unknown option '$arg' (allowed: --slow)" >&2; exit 2 ;;
    esac
done

# Mitsuba's llvm_* variants need libLLVM 17-20 (Debian: libllvm19). Debian 12's
# LLVM 15/16 abort the process on the first render, so alight never uses them.
if ! ls /usr/lib/*-linux-gnu/libLLVM-19.so* /usr/lib/*-linux-gnu/libLLVM.so.19* >/dev/null 2>&1; then
    if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = "0" ]; then
        echo "setup: installing libllvm19 (apt)" >&2
        (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libllvm19) >/dev/null \
            || echo "setup: could not install libllvm19; alight will fall back to the slow scalar variants" >&2
    else
        echo "setup: libLLVM 19 not found and cannot apt-get it (not root or no apt);" \
             "alight will fall back to the slow scalar variants (see 'alight doctor')" >&2
    fi
fi

if [ "$SLOW" = "1" ] && ! command -v chromium >/dev/null 2>&1; then
    if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = "0" ]; then
        echo "setup: installing chromium for the slow tests (apt)" >&2
        (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium) >/dev/null \
            || echo "setup: could not install chromium; the report screenshot test will be skipped" >&2
    else
        echo "setup: chromium not found and cannot apt-get it; the report screenshot test will be skipped" >&2
    fi
fi

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
    "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip >/dev/null 2>&1 || true
.venv/bin/python -m pip install -q -e '.[dev]'
.venv/bin/alight doctor >&2 || echo "setup: alight doctor failed (see above)" >&2
