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
