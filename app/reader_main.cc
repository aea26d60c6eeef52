// mocapdb-reader: the child process that parses FBX and glTF files for
// mocapdb, one request after another, under a memory limit and a time
// limit per file (engine/io/isolated_reader.h).
#include "engine/io/isolated_reader.h"

int main(int argc, char** argv) { return mocapdb::RunReaderChild(argc, argv); }
