"""Pictures: real PNGs of environments with trajectories, and clear errors."""

import io

import matplotlib.image as mpimg
import numpy as np
import pytest

from ard_pp.env.highway import INITIAL_TASKS
from ard_pp.render import render_environment_png


def test_render_writes_a_png_with_the_trajectories(tmp_path):
    states = np.zeros((11, 4))
    states[:, 1] = np.linspace(0, 1.5, 11)
    states[:, 2] = np.pi / 2
    path = tmp_path / "t1.png"
    data = render_environment_png(INITIAL_TASKS[0], {"straight": states}, title="T1", path=str(path))
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert path.read_bytes() == data
    image = mpimg.imread(io.BytesIO(data), format="png")
    assert image.shape[0] > 200 and image.shape[1] > 800
    # A trajectory changes the picture.
    empty = mpimg.imread(io.BytesIO(render_environment_png(INITIAL_TASKS[0])), format="png")
    assert empty.shape == image.shape and not np.allclose(empty, image)


def test_render_rejects_a_bad_task():
    with pytest.raises(ValueError, match="task must have shape"):
        render_environment_png(np.zeros(5))


def test_importing_the_drawing_modules_leaves_the_matplotlib_backend_alone():
    import os
    import subprocess
    import sys

    script = (
        "import matplotlib\n"
        "before = matplotlib.get_backend()\n"
        "import ard_pp.render, ard_pp.figures, ard_pp.env.highway_drawing, ard_pp.env.lavaland_drawing\n"
        "assert matplotlib.get_backend() == before == 'svg', (before, matplotlib.get_backend())\n"
    )
    subprocess.run([sys.executable, "-c", script], check=True, env={**os.environ, "MPLBACKEND": "svg"})
