"""Fixtures shared by the test modules."""
import importlib.util
from pathlib import Path

import pytest
import torch

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.fixture(scope="session")
def model():
    """The default Anny model (13,718 vertices), loaded once for the whole test run."""
    torch.set_num_threads(1)
    from data_tools.bodies import anny_model

    return anny_model()


@pytest.fixture(scope="session")
def sample_body():
    """The shipped sample body (a `Mesh`) and its rest keypoints, in the datasets' 23
    keypoint names (``data_tools.keypoints.KEYPOINT_NAMES``)."""
    from data_tools.keypoints import KEYPOINT_NAMES
    from smf_lite.cli.animate import SAMPLE_ANNOTATION, SAMPLE_MESH
    from smf_lite.io.keypoints import load_annotation
    from smf_lite.io.meshes import load_mesh

    mesh = load_mesh(SAMPLE_MESH)
    return mesh, load_annotation(SAMPLE_ANNOTATION, mesh, list(KEYPOINT_NAMES))


@pytest.fixture(scope="session")
def load_benchmark():
    """``load_benchmark("name")``: the script ``benchmarks/name.py`` imported as a module
    (the benchmarks are scripts, not a package)."""
    def load(name: str):
        spec = importlib.util.spec_from_file_location(name, BENCHMARKS / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module

    return load
