"""Run-time fixes for the Blender this add-on meets (Debian 12 ships 3.4
on Python 3.11 and NumPy 1.24)."""

import builtins

import bpy

_patched = []


def _open_without_U(file, mode="r", *args, **kwargs):
    # Python 3.11 removed the 'U' mode flag that Blender < 3.6's BVH
    # importer passes ('rU'): universal newlines are the default anyway.
    if isinstance(mode, str) and "U" in mode:
        mode = mode.replace("U", "") or "r"
    return builtins.open(file, mode, *args, **kwargs)


def patch_bvh_importer():
    """Makes io_anim_bvh's import_bvh open files with 'r' below 3.6."""
    if bpy.app.version >= (3, 6, 0):
        return False
    try:
        from io_anim_bvh import import_bvh
    except ImportError:
        return False
    if getattr(import_bvh, "open", None) is not _open_without_U:
        import_bvh.open = _open_without_U  # shadows the builtin there only
        _patched.append((import_bvh, "open"))
    return True


def patch_numpy_bool():
    """numpy.bool was removed in NumPy 1.24; Blender 3.4's glTF importer
    still uses it. Restores the alias (it was numpy.bool_'s)."""
    if bpy.app.version >= (3, 6, 0):
        return False
    try:
        import numpy
    except ImportError:
        return False
    if "bool" not in numpy.__dict__:
        numpy.bool = numpy.bool_
        _patched.append((numpy, "bool"))
    return True


def apply():
    patch_bvh_importer()
    patch_numpy_bool()


def undo():
    while _patched:
        mod, name = _patched.pop()
        try:
            delattr(mod, name)
        except AttributeError:
            pass


def bvh_exporter():
    """Blender's BVH exporter module (a core add-on in 3.x and 4.x)."""
    from io_anim_bvh import export_bvh
    return export_bvh
