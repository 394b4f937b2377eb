"""The persistent compilation cache switch."""

from pathlib import Path

import jax
import pytest

from narutojax import compile_cache


def test_cache_folder_from_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(compile_cache.ENV, str(tmp_path / "c"))
    assert compile_cache.default_dir() == tmp_path / "c"
    monkeypatch.setenv(compile_cache.ENV, "off")
    assert compile_cache.default_dir() is None
    monkeypatch.delenv(compile_cache.ENV)
    assert compile_cache.default_dir() == Path.home() / ".cache" / "narutojax" / "jax"


def test_enable_keeps_a_configured_folder_and_can_be_switched_off(monkeypatch, tmp_path):
    configured = jax.config.jax_compilation_cache_dir  # the test suite's (conftest)
    assert configured and compile_cache.enable(tmp_path / "other") == Path(configured)
    assert not (tmp_path / "other").exists()
    monkeypatch.setattr(compile_cache, "_configured_dir", lambda: None)
    monkeypatch.setenv(compile_cache.ENV, "off")
    assert compile_cache.enable() is None


def test_unwritable_folder_is_a_clear_error(monkeypatch, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    monkeypatch.setattr(compile_cache, "_configured_dir", lambda: None)
    with pytest.raises(ValueError, match="cannot create the compilation cache folder"):
        compile_cache.enable(blocker / "jax")
