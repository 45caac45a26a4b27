"""The README's Python example runs as written (slow: full sizes; the pieces have fast tests)."""

import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.slow
def test_the_readme_python_example_runs():
    text = open(os.path.join(ROOT, "README.md")).read()
    start = text.index("```python\n") + len("```python\n")
    code = text[start : text.index("```", start)]
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)  # noqa: S102
    assert namespace["proposal"].tasks.shape == (3, 6)
    assert 0 <= namespace["report"]["posterior"].mean_regret


def test_the_readme_vmapped_sir_example_runs():
    text = open(os.path.join(ROOT, "README.md")).read()
    start = text.index("```python\n# SIR on 8 seeds at once") + len("```python\n")
    code = text[start : text.index("```", start)]
    assert len(code.strip().splitlines()) <= 14  # short enough to read at a glance
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)  # noqa: S102
    states, info = namespace["states"], namespace["info"]
    assert states.z.shape == (8, 4000, 4) and info.resampled.shape == (8,)
    # Eight different seeds: eight different particle sets, each a proper weighted set.
    assert len({float(z.sum()) for z in states.z}) == 8
    assert bool((info.acceptance_rate > 0.2).all())
