// tinygltf 2.7's implementation (Debian's header), compiled here rather than
// linked from Debian's libtinygltf.so: that build is made with stb_image
// and without the macros of tinygltf_config.h, which change TinyGLTF's
// members, and a fuzzer build instruments this copy.
#define TINYGLTF_IMPLEMENTATION
#include "engine/io/tinygltf_config.h"
