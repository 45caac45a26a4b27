"""The README's Python example runs as written (slow: full sizes; the pieces have fast tests)."""

import os
import re
import subprocess

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def first_python_block() -> str:
    text = open(os.path.join(ROOT, "README.md")).read()
    start = text.index("```python\n") + len("```python\n")
    return text[start : text.index("```", start)]


def run_block(code: str, directory, capsys) -> tuple[dict, str]:
    """Run README code as a script in `directory`; returns its namespace and what it printed."""
    os.chdir(directory)
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)  # noqa: S102
    return namespace, capsys.readouterr().out


def check_printed_and_plotted(namespace: dict, printed: str, directory) -> None:
    # Run as a script, the block shows what it computes: the regret, the summary, the warnings.
    assert repr(namespace["report"]["posterior"].mean_regret) in printed
    assert "eti90_lb" in printed and "mcse_mean" in printed
    assert (directory / "posterior.png").stat().st_size > 5_000  # the ArviZ plot it saves


@pytest.mark.slow
def test_the_readme_python_example_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    namespace, printed = run_block(first_python_block(), tmp_path, capsys)
    assert namespace["proposal"].tasks.shape == (3, 6)
    assert 0 <= namespace["report"]["posterior"].mean_regret
    check_printed_and_plotted(namespace, printed, tmp_path)


def test_the_readme_python_example_runs_small_on_lavaland(tmp_path, monkeypatch, capsys):
    """The same block, every line of it, at small sizes on Lavaland (fast; the full one is slow):
    test_worlds_stack's (the experiment runner's "tiny" preset), so it loads the programs that
    file's Lavaland loop compiled."""
    monkeypatch.chdir(ROOT)
    code = first_python_block()
    for old, new in [
        ('make_world("highway")', 'make_world("lavaland")'),
        ("num_normalisers=3000", "num_normalisers=100"),
        (
            "from ard_pp.infer import SIRConfig",
            "from ard_pp.acquire import AcquisitionConfig\nfrom ard_pp.infer import SIRConfig",
        ),
        # Max-info scores 4 candidates with 16 posterior particles (the defaults: 500 and 64).
        (
            "SIRConfig(rejuvenation_steps=10),",
            "SIRConfig(num_particles=500, rejuvenation_steps=2), acquisition=AcquisitionConfig(num_particles=16),",
        ),
        ('"max_info", top_k=3)', '"max_info", top_k=3, num_candidates=4)'),
        ("config.planner, 100)", "config.planner, 12), num_samples=4"),
        ('"speed_over"', '"near_lava"'),
    ]:
        assert code.count(old) == 1, old  # the README still says what this test shrinks
        code = code.replace(old, new)
    namespace, printed = run_block(code, tmp_path, capsys)
    assert namespace["proposal"].tasks.shape == (3, 102)
    assert namespace["session"].world.features[-1] == "near_lava"
    check_printed_and_plotted(namespace, printed, tmp_path)


def readme_block(first_line: str) -> str:
    text = open(os.path.join(ROOT, "README.md")).read()
    start = text.index("```python\n" + first_line) + len("```python\n")
    code = text[start : text.index("```", start)]
    assert len(code.strip().splitlines()) <= 14  # short enough to read at a glance
    return code


def test_the_readme_vmapped_sir_and_smc_examples_run():
    """The two kernel-API blocks, the SMC one continuing the SIR one: 8 independent posteriors each,
    and the two backends' posterior means agree within their seeds' Monte-Carlo error."""
    import numpy as np

    from ard_pp.model import to_log_weights

    namespace: dict = {}
    exec(compile(readme_block("# SIR on 8 seeds at once"), "README.md", "exec"), namespace)  # noqa: S102
    states, info, model = namespace["states"], namespace["info"], namespace["model"]
    assert states.z.shape == (8, 4000, 4) and info.resampled.shape == (8,)
    # Eight different seeds: eight different particle sets, each a proper weighted set.
    assert len({float(z.sum()) for z in states.z}) == 8
    assert bool((info.acceptance_rate > 0.2).all())
    assert bool((states.data_mask == 1).all())  # each has seen the one observation
    sir_means = np.einsum("sn,snf->sf", np.exp(states.log_importance_weights), to_log_weights(states.z, model))

    exec(compile(readme_block("# Adaptive tempered SMC on the same 8 seeds"), "README.md", "exec"), namespace)  # noqa: S102
    states, info = namespace["states"], namespace["info"]
    assert bool((states.tempered.tempering_param == 1).all()) and info.tempering_param.shape == (8,)
    particles = states.tempered.particles.z
    assert particles.shape == (8, 2000, 4) and len({float(z.sum()) for z in particles}) == 8
    smc_means = np.einsum("sn,snf->sf", states.tempered.weights, to_log_weights(particles, model))
    error = np.sqrt(sir_means.var(axis=0, ddof=1) / 8 + smc_means.var(axis=0, ddof=1) / 8)
    np.testing.assert_array_less(np.abs(sir_means.mean(axis=0) - smc_means.mean(axis=0)), 4 * error)


def test_no_tracked_file_refers_to_documents_outside_the_repository():
    """The project's reference is docs/: no tracked file may send a reader to the design documents
    kept outside the repository (names built in pieces so this file does not match itself)."""
    outside = ["SP" + "EC", "WORLDS" + ".md", "DESIGN" + ".md", "STYLE" + ".md"]
    pattern = re.compile("|".join(rf"\b{re.escape(name)}\b" for name in outside))
    try:
        listed = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    offending = []
    for path in listed.decode().split("\0"):
        full = os.path.join(ROOT, path)
        if not path or not os.path.isfile(full):
            continue
        with open(full, "rb") as handle:
            content = handle.read()
        if b"\0" in content:  # binary
            continue
        for number, line in enumerate(content.decode("utf-8", errors="replace").splitlines(), 1):
            if pattern.search(line):
                offending.append(f"{path}:{number}: {line.strip()}")
    assert not offending, "\n".join(offending)


def test_links_between_the_readme_and_the_reference_docs_resolve():
    """Every relative link in README.md and docs/*.md names a file that exists, and a #section a
    heading of it (GitHub's anchors: lower case, punctuation dropped, spaces as hyphens)."""

    def anchors(path: str) -> set[str]:
        with open(path) as handle:
            headings = [line.lstrip("#").strip() for line in handle if line.startswith("#")]
        return {re.sub(r"[^\w\- ]", "", h.lower()).replace(" ", "-") for h in headings}

    pages = ["README.md"] + [os.path.join("docs", name) for name in sorted(os.listdir(os.path.join(ROOT, "docs")))]
    broken = []
    for page in (p for p in pages if p.endswith(".md")):
        with open(os.path.join(ROOT, page)) as handle:
            text = handle.read()
        for target, anchor in re.findall(r"\]\(([^)#\s:]+)(?:#([^)\s]+))?\)", text):
            path = os.path.normpath(os.path.join(ROOT, os.path.dirname(page), target))
            if not os.path.exists(path):
                broken.append(f"{page}: {target} does not exist")
            elif anchor and path.endswith(".md") and anchor not in anchors(path):
                broken.append(f"{page}: {target}#{anchor} names no heading")
    assert not broken, "\n".join(broken)
