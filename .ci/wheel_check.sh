#!/usr/bin/env bash
# Wheel check: what `pip install .` ships, installed the way a user gets it (not the editable
# install that `make setup` makes and every test runs against). Run by `make wheel-check` and by
# .ci/run after `make test`.
#
#   1. builds the wheel from a copy of the checkout (git's tracked and unignored files) in a temp
#      dir, so no build/ or *.egg-info is left in the tree and no stale build/lib file from a
#      deleted module can slip into the wheel; pip checks pyproject's build requirements against
#      .venv (--no-build-isolation --check-build-dependencies: nothing is downloaded);
#   2. installs it with --no-deps into a FRESH venv in another temp dir (outside the source tree);
#   3. from a working directory outside the source tree: checks that jose_gym (and every module
#      below) is the wheel's copy in the fresh venv, not the checkout's; compares the installed
#      files with the checkout's jose_gym/ and envs/ (every module and data file shipped, envs/
#      as jose_gym/envs/); runs `jose --help`; imports every public module of jose_gym (found by
#      pkgutil.walk_packages over the installed package, so a new module is covered without
#      editing this script); makes, resets and steps JoSE-MuscleFinger-v0 (loads its .xml);
#      and runs `pip check` (the wheel's install_requires against the locked versions).
#
# Dependencies (WHEEL_CHECK_DEPS), measured on the 2-core machine CI runs on, no pip cache:
#   reuse (default, CI): the fresh venv gets .venv's installed packages through one .pth file
#     naming .venv's site-packages. A path line in a .pth is only appended to sys.path, so .venv's
#     own .pth files, its editable-install finder among them, are not run: jose_gym can only come
#     from the wheel, and step 3 checks that it does. 12-15 s in all, no network.
#   fresh: `pip install <wheel> -c requirements/lock.txt`, the wheel's own install_requires at
#     the locked versions and nothing else (no dev or notebook tools), so an import of a package
#     that setup.cfg doesn't declare fails here, which "reuse" can't catch. 1.9 GB, most of it
#     torch (pip takes it from this machine's disk): 70-80 s to install, 92 s in all on an idle
#     machine, 179 s with the other core busy (deleting the venv alone took over a minute).
#     (`-r requirements/lock.txt`, every locked package, took as long: 92 s in all, idle.)
# CI runs "reuse": 6 to 12 times faster, offline, and well inside CI's budget. Before a release,
# or after changing install_requires: `WHEEL_CHECK_DEPS=fresh make wheel-check`.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)"
PY="${VENV_PYTHON:-$ROOT/.venv/bin/python}" # .venv's python: has pip and setuptools
MODE="${WHEEL_CHECK_DEPS:-reuse}"
case "$MODE" in reuse | fresh) ;; *)
	echo "wheel-check: WHEEL_CHECK_DEPS must be reuse or fresh, not '$MODE'" >&2
	exit 2
	;;
esac
[[ -x "$PY" ]] || {
	echo "wheel-check: no $PY (run make setup first)" >&2
	exit 2
}

WORK="$(mktemp -d "${TMPDIR:-/tmp}/jose-wheel-check.XXXXXX")"
WORK="$(cd "$WORK" && pwd -P)"
trap 'rm -rf "$WORK"' EXIT
case "$WORK/" in "$ROOT"/*)
	echo "wheel-check: temp dir $WORK lies inside the source tree $ROOT; set TMPDIR" >&2
	exit 2
	;;
esac
SECONDS=0
step() { printf 'wheel-check [%3ds] %s\n' "$SECONDS" "$*"; }

git -C "$ROOT" rev-parse --git-dir >/dev/null 2>&1 || {
	echo "wheel-check: $ROOT is not a git checkout (the build copies git's file list)" >&2
	exit 2
}
step "copying the checkout (tracked and unignored files) to $WORK/src"
mkdir "$WORK/src" "$WORK/dist" "$WORK/run"
git -C "$ROOT" ls-files -z --cached --others --exclude-standard |
	(cd "$ROOT" && while IFS= read -r -d '' f; do if [[ -f "$f" ]]; then printf '%s\0' "$f"; fi; done) |
	tar -C "$ROOT" --null -T - -cf - | tar -C "$WORK/src" -xf -

step "building the wheel ($("$PY" -m pip --version | cut -d' ' -f1-2), $("$PY" -c 'import setuptools; print("setuptools", setuptools.__version__)'))"
"$PY" -m pip wheel --quiet --no-deps --no-build-isolation --check-build-dependencies \
	--no-cache-dir -w "$WORK/dist" "$WORK/src"
WHEELS=("$WORK"/dist/*.whl)
[[ ${#WHEELS[@]} -eq 1 && -f "${WHEELS[0]}" ]] || {
	echo "wheel-check: expected one wheel, got: ${WHEELS[*]}" >&2
	exit 1
}
WHEEL="${WHEELS[0]}"
step "built $(basename "$WHEEL"); its folders:"
"$PY" - "$WHEEL" <<'PY'
import sys
import zipfile

names = zipfile.ZipFile(sys.argv[1]).namelist()
for folder in sorted({name.rpartition("/")[0] for name in names}):
    print(f"    {folder}/ ({sum(n.rpartition('/')[0] == folder for n in names)} files)")
PY

step "creating a fresh venv in $WORK/venv"
"$PY" -m venv --without-pip "$WORK/venv"
VPY="$WORK/venv/bin/python"
SITE="$("$VPY" -c 'import sysconfig; print(sysconfig.get_path("purelib"))')"

# The wheel goes in first, into an empty venv: pip never sees .venv's editable jose_gym.
step "installing the wheel into it (dependencies: $MODE)"
if [[ "$MODE" == fresh ]]; then
	"$PY" -m pip --python "$VPY" install --quiet "$WHEEL" -c "$ROOT/requirements/lock.txt"
else
	"$PY" -m pip --python "$VPY" install --quiet --no-deps --no-index --no-cache-dir "$WHEEL"
	DEPS="$("$PY" -c 'import sysconfig; print(sysconfig.get_path("purelib"))')"
	PLAT="$("$PY" -c 'import sysconfig; print(sysconfig.get_path("platlib"))')"
	printf '%s\n' "$DEPS" "$PLAT" >"$SITE/_jose_wheel_check_deps.pth"
	step "reusing .venv's packages: $SITE/_jose_wheel_check_deps.pth -> $DEPS"
fi

# Everything below runs from outside the source tree, with nothing of it on the path.
cd "$WORK/run"
unset PYTHONPATH PYTHONHOME PYTHONSTARTUP
export PYTHONNOUSERSITE=1 PYTHONDONTWRITEBYTECODE=1

step "pip check (the wheel's install_requires against the installed versions)"
# One known conflict is allowed, and only in reuse mode, where .venv's test-only packages are
# visible: rliable 1.2.0 declares arch<8, but arch 7 does not import with the lock's pandas 3, so
# requirements/sweep.txt installs arch 8 with --no-deps (jose_gym.experiments.statistics adapts
# rliable to it). Any other line fails the check.
KNOWN_CONFLICT='^rliable 1\.2\.0 has requirement arch<8\.0,>=5\.3\.1, but you have arch 8\.'
if ! "$PY" -m pip --python "$VPY" check >"$WORK/pip-check.txt" 2>&1; then
	if [[ "$MODE" == reuse ]] && ! grep -v -E "$KNOWN_CONFLICT" "$WORK/pip-check.txt" | grep -q .; then
		sed 's/^/    allowed (requirements\/sweep.txt): /' "$WORK/pip-check.txt"
	else
		cat "$WORK/pip-check.txt" >&2
		exit 1
	fi
fi

step "jose --help"
"$WORK/venv/bin/jose" --help >"$WORK/jose-help.txt"
head -n 1 "$WORK/jose-help.txt" | sed 's/^/    /'

step "importing jose_gym from the wheel, every public module, the shipped files, one env"
"$VPY" - "$WORK/venv" "$ROOT" "$WORK/src" <<'PY'
import importlib
import importlib.metadata
import pkgutil
import sys
from pathlib import Path

venv, root, src = (Path(p).resolve() for p in sys.argv[1:])


def check_location(name, file):
    path = Path(file).resolve()
    if not path.is_relative_to(venv) or path.is_relative_to(root):
        sys.exit(f"wheel-check: {name} comes from {path}, not from the wheel in {venv}")


import jose_gym  # noqa: E402

check_location("jose_gym", jose_gym.__file__)
dist = importlib.metadata.distribution("jose_gym")
check_location("jose_gym's metadata", dist.locate_file("jose_gym/__init__.py"))
package_dir = Path(jose_gym.__file__).resolve().parent
print(f"    jose_gym {jose_gym.__version__} from {package_dir}")

# Every file of the checkout's jose_gym/ and envs/ (envs/ as jose_gym/envs/) is installed.
expected = {}
for folder, target in (("jose_gym", package_dir), ("envs", package_dir / "envs")):
    for path in (src / folder).rglob("*"):
        rel = path.relative_to(src / folder)
        if path.is_file() and "__pycache__" not in rel.parts and path.suffix != ".pyc":
            expected[f"{folder}/{rel}"] = target / rel
missing = sorted(name for name, path in expected.items() if not path.is_file())
if missing:
    sys.exit(f"wheel-check: the wheel lacks {len(missing)} file(s) of the checkout: {missing}")
data = sorted(name for name in expected if not name.endswith(".py"))
print(f"    all {len(expected)} files of jose_gym/ and envs/ installed; data files: {data}")

failures = []
packages = pkgutil.walk_packages(jose_gym.__path__, "jose_gym.", onerror=failures.append)
names = sorted(
    {"jose_gym"}
    | {m.name for m in packages if not any(p.startswith("_") for p in m.name.split("."))}
)
for name in names:
    try:
        module = importlib.import_module(name)
    except Exception as error:  # report every module that fails, not only the first
        failures.append(f"{name}: {type(error).__name__}: {error}")
        continue
    check_location(name, module.__file__)
if failures:
    sys.exit("wheel-check: modules that fail to import:\n  " + "\n  ".join(map(str, failures)))
subpackages = sorted(n for n in names if hasattr(sys.modules[n], "__path__"))
print(f"    imported {len(names)} public modules; packages: {', '.join(subpackages)}")

import gymnasium as gym  # noqa: E402

env = gym.make("JoSE-MuscleFinger-v0")
obs, _ = env.reset(seed=0)
env.action_space.seed(0)
obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
check_location("the env", sys.modules[type(env.unwrapped).__module__].__file__)
print(
    f"    JoSE-MuscleFinger-v0: reset and one step, action space {env.action_space.shape}, "
    f"observation {obs.shape}, reward {float(reward):.4f}"
)
env.close()
PY

step "passed: the wheel ships every package, module and data file, and works installed"
