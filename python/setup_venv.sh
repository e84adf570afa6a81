#!/usr/bin/env bash
# Create or update the project venv (<repo>/.venv) and install the reference package.
# Idempotent: pip runs only when a pinned requirement is missing or differs.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/.." && pwd)"
venv="${VENV:-$repo/.venv}"
py="${PYTHON:-python3}"

[ -x "$venv/bin/python" ] || "$py" -m venv "$venv"
if ! "$venv/bin/python" - "$here/requirements.txt" <<'PY'
import sys
from importlib.metadata import version, PackageNotFoundError
ok = True
for line in open(sys.argv[1]):
    line = line.split("#")[0].strip()
    if not line:
        continue
    name, _, want = line.partition("==")
    try:
        have = version(name)
    except PackageNotFoundError:
        ok = False; continue
    if want and have.split("+")[0] != want:
        ok = False
sys.exit(0 if ok else 1)
PY
then
    "$venv/bin/pip" install --disable-pip-version-check -q -r "$here/requirements.txt"
fi
if ! (cd / && "$venv/bin/python" -c "import heightformer_ref") 2>/dev/null; then
    iso=""
    "$venv/bin/python" -c "import setuptools" 2>/dev/null && iso="--no-build-isolation"
    "$venv/bin/pip" install --disable-pip-version-check -q --no-deps $iso -e "$here"
fi
echo "venv ready: $venv"
