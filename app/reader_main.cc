// mocapdb-reader: the child process that parses one FBX or glTF file for
// mocapdb under a time and memory limit (engine/io/isolated_reader.h).
#include "engine/io/isolated_reader.h"

int main(int argc, char** argv) { return mocapdb::RunReaderChild(argc, argv); }
