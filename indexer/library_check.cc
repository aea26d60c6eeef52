#include "indexer/library_check.h"

#include "engine/model/keyframe_model.h"

namespace mocapdb {

Result<std::vector<std::string>> CheckLibrary(const Library& library) {
  Result<std::vector<std::string>> problems = library.CheckConsistency();
  if (!problems.ok()) return problems.status();
  Result<std::vector<ModelRecord>> models = library.ListModels();
  if (!models.ok()) return models.status();
  for (const ModelRecord& m : *models) {
    const std::string who =
        "model " + std::to_string(m.id) + " '" + m.name + "'";
    Result<std::string> bytes = library.ModelBytes(m.id);
    if (!bytes.ok()) {
      problems->push_back(who + ": " + bytes.status().message());
      continue;
    }
    // The checksum alone: loading every model would start LibTorch.
    if (Status s = VerifyModelFileChecksum(*bytes, who); !s.ok())
      problems->push_back(s.message());
  }
  return problems;
}

}  // namespace mocapdb
