"""The wheel: built from the checkout, installed in a clean virtual environment, used from an empty folder."""

from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

import droneoffline
from droneoffline.data.suite.recipes import default_recipes_dir

REPO = Path(__file__).resolve().parents[1]

# one worker builds the wheel for all of these (setuptools writes REPO/build and the egg-info,
# which two builds at once would share); `make test` runs with --dist loadgroup
pytestmark = pytest.mark.xdist_group("wheel")


def _run(*args: str | Path, cwd: Path, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    result = subprocess.run(
        [str(a) for a in args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600, check=False
    )
    assert result.returncode == 0, result.stdout + result.stderr
    return result


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    pip = [sys.executable, "-m", "pip"]
    _run(*pip, "wheel", "--no-deps", "--no-build-isolation", "--quiet", REPO, "-w", out, cwd=out)
    (found,) = out.glob("droneoffline-*.whl")
    return found


def test_the_wheel_carries_the_suite_and_its_version_from_one_place(wheel: Path) -> None:
    assert wheel.name.startswith(f"droneoffline-{droneoffline.__version__}-")
    names = set(zipfile.ZipFile(wheel).namelist())
    shipped = {p.relative_to(REPO / "datasets") for p in (REPO / "datasets").rglob("*") if p.is_file()}
    assert shipped and {f"droneoffline/_datasets/{p}" for p in shipped} <= names
    assert any(n.startswith("droneoffline/teachers/shipped/") and n.endswith(".pt") for n in names)
    # one copy in the repository: the package's folder is a link to datasets/
    assert (REPO / "droneoffline" / "_datasets").is_symlink()
    assert default_recipes_dir().resolve() == (REPO / "datasets").resolve()


def test_the_installed_wheel_builds_and_verifies_a_dataset_from_an_empty_folder(
    wheel: Path, tmp_path: Path
) -> None:
    venv = tmp_path / "venv"
    _run(sys.executable, "-m", "venv", "--without-pip", venv, cwd=tmp_path)
    python = venv / "bin" / "python"
    # the project's own environment supplies the dependencies, so nothing is downloaded; its
    # editable droneoffline is not seen (a .pth path entry does not run that folder's .pth files)
    purelib = Path(sysconfig.get_paths()["purelib"])
    site = Path(
        _run(
            python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])", cwd=tmp_path
        ).stdout.strip()
    )
    (site / "project-deps.pth").write_text(f"{purelib}\n")
    _run(
        sys.executable,
        "-m",
        "pip",
        "--python",
        python,
        "install",
        "--no-deps",
        "--quiet",
        wheel,
        cwd=tmp_path,
    )
    where = _run(python, "-c", "import droneoffline; print(droneoffline.__file__)", cwd=tmp_path).stdout
    assert Path(where.strip()).is_relative_to(site)
    package = Path(where.strip()).parent
    before = sorted(p.relative_to(package) for p in package.rglob("*") if "__pycache__" not in p.parts)

    empty = tmp_path / "empty"
    empty.mkdir()
    env = {**os.environ, "MINARI_DATASETS_PATH": str(tmp_path / "minari"), "OMP_NUM_THREADS": "1"}
    cli = venv / "bin" / "droneoffline"
    built = _run(cli, "datasets", "build", "hover-expert-v0", "--workers", "2", cwd=empty, env=env)
    assert "matches checksums" in built.stdout
    verified = _run(cli, "datasets", "verify", "hover-expert-v0", cwd=empty, env=env)
    assert "hover-expert-v0" in verified.stdout and " OK " in verified.stdout
    # the card went beside the dataset; nothing was written into the package or the folder
    assert (tmp_path / "minari/droneoffline/hover/expert-v0/card.md").is_file()
    after = sorted(p.relative_to(package) for p in package.rglob("*") if "__pycache__" not in p.parts)
    assert after == before and not any(empty.iterdir())


def test_the_envs_import_pybullet_without_its_banner_which_a_plain_import_prints() -> None:
    def stderr_of(code: str) -> str:
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
        return done.stderr

    assert "pybullet build time" in stderr_of("import pybullet")  # what is being silenced
    assert "pybullet build time" not in stderr_of("import droneoffline.envs, pybullet")
    # Python's stderr replaced (a notebook, a capture): the C code's descriptor is silenced still
    replaced = "import io, sys; sys.stderr = io.StringIO(); import droneoffline.envs"
    assert "pybullet build time" not in stderr_of(replaced)
    # the descriptor comes back: what C code writes after the block still shows
    after = "import os, droneoffline.envs; os.write(2, b'still here')"
    assert stderr_of(after) == "still here"


def test_quiet_fd_silences_the_descriptor_for_the_block_only() -> None:
    code = (
        "import os\n"
        "from droneoffline.heavy import quiet_fd\n"
        "os.write(2, b'before ')\n"
        "with quiet_fd(2):\n"
        "    os.write(2, b'inside ')\n"
        "os.write(2, b'after')\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stderr == "before after"
