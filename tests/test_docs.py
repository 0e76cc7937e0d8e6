"""The documentation site builds: ``mkdocs build --strict`` (mkdocs.yml; a broken link, anchor
or API reference fails it), and its API reference lists every public name of ``jaxcal``."""

import html
import importlib.util
import os
import re
import subprocess
import sys
import types

import pytest

import jaxcal

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("mkdocs") is None or importlib.util.find_spec("mkdocstrings") is None,
    reason="mkdocs and mkdocstrings are not installed (they come with the dev extra: pip install -e '.[dev]')",
)


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """The site, built once for the module's tests."""
    out = tmp_path_factory.mktemp("site")
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    done = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)],
        capture_output=True, text=True, cwd=ROOT, env=env, timeout=600,
    )
    return done, out


def test_the_site_builds_strictly(site):
    done, out = site
    assert done.returncode == 0, done.stdout + done.stderr
    assert (out / "index.html").is_file()


def test_the_api_page_of_jaxcal_lists_every_public_name(site):
    done, out = site
    assert done.returncode == 0, done.stdout + done.stderr
    page = html.unescape((out / "api" / "jaxcal" / "index.html").read_text(encoding="utf-8"))
    anchors = set(re.findall(r'id="jaxcal\.([A-Za-z_]\w*)"', page))
    missing = []
    for name in jaxcal.__all__:
        if isinstance(getattr(jaxcal, name), types.ModuleType):
            # A namespace has a page of its own; the jaxcal page links to it.
            if f"jaxcal.{name}" not in page:
                missing.append(name)
        elif name not in anchors:
            missing.append(name)
    assert not missing, missing


@pytest.mark.parametrize("namespace", ["io", "measurements", "models", "design", "study", "testing", "internal"])
def test_every_namespace_has_its_page(site, namespace):
    done, out = site
    assert done.returncode == 0, done.stdout + done.stderr
    module = importlib.import_module(f"jaxcal.{namespace}")
    page = html.unescape((out / "api" / namespace / "index.html").read_text(encoding="utf-8"))
    anchors = set(re.findall(rf'id="jaxcal\.{namespace}\.([A-Za-z_]\w*)"', page))
    missing = [name for name in module.__all__
               if not isinstance(getattr(module, name), types.ModuleType) and name not in anchors]
    assert not missing, missing
