"""Headless Blender tests: the add-on registered once from the source tree.

`addon` (session scope, autouse) imports ropemocap_addon and calls its
register(), as Blender does when the extension is enabled; tests that need an
empty scene use `clean_scene` (bpy.ops.wm.read_homefile(use_empty=True), which
keeps registered classes). The packaging test installs the built zip in its
own subprocess, so both registrations never meet in one process.
"""

from __future__ import annotations

import importlib.util

import pytest

HAVE_BPY = importlib.util.find_spec("bpy") is not None


@pytest.fixture(scope="session", autouse=True)
def addon():
    if not HAVE_BPY:
        yield None
        return
    import bpy

    import ropemocap_addon

    try:
        bpy.ops.ropemocap.import_session.get_rna_type()
        already = True  # registered by someone else in this process: leave it to them
    except KeyError:
        already = False
    if not already:
        ropemocap_addon.register()
    yield ropemocap_addon
    if not already:
        ropemocap_addon.unregister()


@pytest.fixture
def clean_scene():
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    return bpy.context.scene
