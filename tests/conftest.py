import os
import pathlib

import pytest

# Keep torch and BLAS to the two cores CI has; tests run in parallel processes.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

REPO = pathlib.Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"

# small, fast TPGP training for unit tests (the full model is checked in the slow tests); the
# rollout's choices on held-out demos are off, so that each test sees the mechanism it names
TPGP_FAST = dict(n_inducing=40, iterations=60, lr=0.05, batch_size=256, relevance_iterations=80,
                 relevance_inducing=16, relevance_lr=0.08, relevance_delay=0.0, transit_bridge=False)


def assert_generated_files_current(files: dict, directory, command: str):
    """Every generated file {name: image array or text} is on disk in `directory` as generated
    (else: run `command`)."""
    import cv2
    import numpy as np

    for name, content in files.items():
        path = pathlib.Path(directory) / name
        assert path.is_file(), f"{path} missing: run {command}"
        if isinstance(content, np.ndarray):
            assert np.array_equal(cv2.imread(str(path)), content), f"{name} is stale: run {command}"
        else:
            assert path.read_text() == content, f"{name} is stale: run {command}"


def load_benchmark(name: str):
    """A script of benchmarks/ (not a package) imported as a module, to test its functions."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, REPO / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture
def shared_dir():
    return SHARED


@pytest.fixture(scope="module")
def demos():
    """Nine demos of the paper's two-frame task (seed 0), for the TPGP unit tests."""
    from skills import tasks

    return tasks.two_frame(9, seed=0)


@pytest.fixture(scope="module")
def configs():
    """Six new two-frame configurations (seed 77)."""
    from skills import tasks

    return tasks.sample_configurations("two-frame", 6, seed=77)
