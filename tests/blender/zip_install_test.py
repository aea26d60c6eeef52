"""Installs the add-on's zip the way a user does (Preferences > Add-ons >
Install...) into a scratch user folder and enables it.

blender -b --factory-startup --python-exit-code 1 \
    --python tests/blender/zip_install_test.py -- ZIP
"""

import os
import sys

import addon_utils
import bpy

zip_path = sys.argv[sys.argv.index("--") + 1]
r = bpy.ops.preferences.addon_install(filepath=zip_path, overwrite=True)
assert "FINISHED" in r, r


def fail(e):
    raise RuntimeError("enabling the installed add-on failed: %s" % e)


mod = addon_utils.enable("mocapdb_blender", default_set=True,
                         handle_error=fail)
assert mod is not None and "mocapdb_blender" in bpy.context.preferences.addons
where = os.path.realpath(mod.__file__)
scripts = os.path.realpath(os.environ["BLENDER_USER_SCRIPTS"])
assert where.startswith(scripts), (where, scripts)
assert hasattr(bpy.ops.mocapdb, "apply")
print("ok: installed from %s and enabled from %s" % (zip_path, where))
