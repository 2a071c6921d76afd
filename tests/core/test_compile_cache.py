"""The persistent compilation cache's folder and switches (`aspace_jax.core.compile_cache`)
and the command's use of it."""

import os
import subprocess
import sys
from pathlib import Path

import jax
import pytest
from jax.experimental.compilation_cache import compilation_cache as jax_cache

from aspace_jax import cli
from aspace_jax.core import compile_cache

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def jax_cache_restored():
    """The session's cache settings put back after the test (the suite shares one)."""
    saved = (jax.config.jax_compilation_cache_dir, jax.config.jax_persistent_cache_min_compile_time_secs)
    yield
    jax.config.update("jax_compilation_cache_dir", saved[0])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", saved[1])
    jax_cache.reset_cache()


def test_default_folder_is_the_user_cache(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert compile_cache.default_dir() == tmp_path / "aspace-jax" / "xla"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert compile_cache.default_dir() == tmp_path / "home" / ".cache" / "aspace-jax" / "xla"


def test_which_folder_and_when_off(monkeypatch, tmp_path, jax_cache_restored):
    before = jax.config.jax_compilation_cache_dir
    # JAX's own variable wins and is left to JAX
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "jax"))
    monkeypatch.setenv(compile_cache.ENV, "off")
    assert compile_cache.enable(tmp_path / "arg") == tmp_path / "jax"
    assert jax.config.jax_compilation_cache_dir == before and not (tmp_path / "arg").exists()
    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR")
    for off in ("off", "0", "False", " no ", ""):
        monkeypatch.setenv(compile_cache.ENV, off)
        assert compile_cache.enable(tmp_path / "arg") is None
    assert jax.config.jax_compilation_cache_dir == before and not (tmp_path / "arg").exists()
    # the variable names the folder, before the argument
    monkeypatch.setenv(compile_cache.ENV, str(tmp_path / "env"))
    assert compile_cache.enable(tmp_path / "arg") == tmp_path / "env"
    assert jax.config.jax_compilation_cache_dir == str(tmp_path / "env") and (tmp_path / "env").is_dir()
    monkeypatch.delenv(compile_cache.ENV)
    assert compile_cache.enable(tmp_path / "arg" / "deep") == tmp_path / "arg" / "deep"
    assert jax.config.jax_compilation_cache_dir == str(tmp_path / "arg" / "deep")
    assert jax.config.jax_persistent_cache_min_compile_time_secs == 0.0


def test_a_folder_that_cannot_be_made_is_a_warning(monkeypatch, tmp_path, jax_cache_restored):
    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR", raising=False)
    monkeypatch.delenv(compile_cache.ENV, raising=False)
    (tmp_path / "file").write_text("")
    before = jax.config.jax_compilation_cache_dir
    with pytest.warns(UserWarning, match=r"compilation cache off: cannot create .*file/xla"):
        assert compile_cache.enable(tmp_path / "file" / "xla") is None
    assert jax.config.jax_compilation_cache_dir == before


def test_the_command_enables_it_unless_told_not_to(monkeypatch, capsys):
    calls = []
    monkeypatch.setattr(compile_cache, "enable", lambda *a, **k: calls.append(a))
    model = str(REPO / "tests" / "data" / "missing.npz")
    cli.main(["info", model])  # fails (no such file), after the cache was switched on
    assert calls == [()]
    cli.main(["--no-compile-cache", "info", model])
    assert calls == [()]
    assert "--no-compile-cache" in cli.build_parser().format_help()


def test_a_second_process_reads_the_programs_of_the_first(tmp_path):
    """Two fresh processes with the cache in the user cache folder: the first writes its
    program, the second finds it there (JAX's log of a cache hit)."""
    code = (
        "import sys, logging, jax, jax.numpy as jnp\n"
        "from aspace_jax.core import compile_cache\n"
        "print(compile_cache.enable())\n"
        "logging.basicConfig(level=logging.DEBUG, stream=sys.stdout)\n"
        "jax.config.update('jax_debug_log_modules', 'jax._src.compiler')\n"
        "print(float(jax.jit(lambda x: jnp.sin(x) @ x.T)(jnp.eye(3)).sum()))\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_COMPILATION_CACHE_DIR", compile_cache.ENV)}
    env.update(XDG_CACHE_HOME=str(tmp_path), JAX_PLATFORMS="cpu", PYTHONPATH=str(REPO))
    folder = tmp_path / "aspace-jax" / "xla"
    outs = []
    for _ in range(2):
        r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr[-2000:]
        outs.append(r.stdout)
    assert outs[0].splitlines()[0] == str(folder)
    assert any(f.name.startswith("jit__lambda") for f in folder.iterdir()), sorted(os.listdir(folder))
    hit = "Persistent compilation cache hit for 'jit__lambda'"
    assert hit not in outs[0] and hit in outs[1]
