"""Fixtures: the `dfr` binary of the same checkout (the CLI the package is checked against),
the stock plugins it found, and a workspace holding the simulated MIRA dataset."""

import json
import os
import subprocess
from pathlib import Path

import pytest

import dfr

REPO = Path(__file__).resolve().parents[2]


def _binary() -> Path:
    given = os.environ.get("DFR_BIN")
    found = Path(given) if given else REPO / "target" / "debug" / "dfr"
    if not found.is_file():
        pytest.fail(f"no dfr binary at {found}: run `cargo build --workspace` (or set DFR_BIN)")
    return found


@pytest.fixture(scope="session")
def dfr_bin() -> Path:
    return _binary()


@pytest.fixture(scope="session", autouse=True)
def plugin_path() -> str:
    """The stock plugins: DFR_PLUGIN_PATH as given, else the build folder of the binary."""
    path = os.environ.get("DFR_PLUGIN_PATH") or str(_binary().parent)
    os.environ["DFR_PLUGIN_PATH"] = path
    return path


class Cli:
    """Runs the real `dfr` binary on a workspace."""

    def __init__(self, binary: Path, workspace: Path):
        self.binary = binary
        self.workspace = workspace

    def run(self, *args: str, check: bool = True) -> subprocess.CompletedProcess:
        done = subprocess.run(
            [str(self.binary), "--workspace", str(self.workspace), *args],
            capture_output=True,
            text=True,
        )
        if check and done.returncode != 0:
            raise AssertionError(f"dfr {' '.join(args)} failed: {done.stderr}")
        return done

    def json(self, *args: str):
        return json.loads(self.run(*args, "--json").stdout)

    def error(self, *args: str) -> str:
        done = self.run(*args, check=False)
        assert done.returncode == 1, (done.returncode, done.stdout, done.stderr)
        lines = [l for l in done.stderr.splitlines() if l.startswith("error: ")]
        assert lines, done.stderr
        return lines[-1][len("error: "):]


@pytest.fixture(scope="session")
def mira(tmp_path_factory, dfr_bin):
    """A workspace with the simulated MIRA dataset (the CLI's default seed and reps), mined
    once by the package: (workspace, run, cli)."""
    root = tmp_path_factory.mktemp("mira") / "ws"
    ws = dfr.Workspace(root, progress=False)
    ws.simulate_mira()
    run = ws.mine("mira")
    return ws, run, Cli(dfr_bin, root)


@pytest.fixture
def cli_on(dfr_bin):
    return lambda root: Cli(dfr_bin, Path(root))
