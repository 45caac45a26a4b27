"""`ard_pp.enable_compilation_cache`: an explicit opt-in that makes JAX store compiled code on disk,
which importing ard_pp never does."""

import os
import subprocess
import sys

SCRIPT = """
import sys, jax, jax.numpy as jnp
import ard_pp
before = jax.config.jax_compilation_cache_dir
folder = ard_pp.enable_compilation_cache(sys.argv[1], min_compile_seconds=0)
assert before is None, before  # importing ard_pp changed nothing
assert folder == sys.argv[1] and jax.config.jax_compilation_cache_dir == folder
jax.jit(lambda x: jnp.sin(x) * 2.0 + 1.0)(jnp.arange(7.0)).block_until_ready()
"""


def run(folder) -> None:
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    subprocess.run([sys.executable, "-c", SCRIPT, str(folder)], check=True, capture_output=True, text=True, env=env)


def test_enabling_the_cache_writes_compiled_code_to_the_folder_and_importing_does_not(tmp_path):
    folder = tmp_path / "jax-cache"
    run(folder)
    entries = sorted(p.name for p in folder.iterdir())
    assert entries, "a jitted function compiled with the cache on should have been stored"
    run(folder)  # a second process finds the entry: nothing new is written for the same function
    assert sorted(p.name for p in folder.iterdir()) == entries


def test_the_default_folder_follows_xdg_cache_home(monkeypatch, tmp_path):
    from ard_pp.compilation_cache import default_cache_dir

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert default_cache_dir() == str(tmp_path / "ard-pp" / "jax")
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert default_cache_dir().endswith("/.cache/ard-pp/jax")
