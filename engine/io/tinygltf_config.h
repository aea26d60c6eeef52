// The one way to include tinygltf in mocapdb: the same macros in every file
// (they change TinyGLTF's default members), no stb_image, no external
// images. The implementation is compiled once, in tinygltf_impl.cc.
#pragma once

// Renamed: libdraco (which Assimp links) exports an older tinygltf under
// the same names, and the dynamic linker bound our calls to it (an invalid
// free in ~TinyGLTF, seen in a test binary whose link order put draco first).
#define tinygltf mocapdb_tinygltf
#define TINYGLTF_NO_STB_IMAGE
#define TINYGLTF_NO_STB_IMAGE_WRITE
#define TINYGLTF_NO_EXTERNAL_IMAGE
#include <tiny_gltf.h>
