#include "indexer/default_model.h"

#include "engine/model/keyframe_model.h"
#include "indexer/encode.h"

#if MOCAPDB_HAS_DEFAULT_MODEL
// The file's bytes, placed in read-only data by the assembler.
__asm__(
    ".section .rodata\n"
    ".balign 16\n"
    ".global mocapdb_default_model_begin\n"
    "mocapdb_default_model_begin:\n"
    ".incbin \"" MOCAPDB_DEFAULT_MODEL_FILE
    "\"\n"
    ".global mocapdb_default_model_end\n"
    "mocapdb_default_model_end:\n"
    ".previous\n");
extern "C" const char mocapdb_default_model_begin[];
extern "C" const char mocapdb_default_model_end[];
#endif

namespace mocapdb {

std::string_view DefaultModelBytes() {
#if MOCAPDB_HAS_DEFAULT_MODEL
  return std::string_view(
      mocapdb_default_model_begin,
      static_cast<std::size_t>(mocapdb_default_model_end -
                               mocapdb_default_model_begin));
#else
  return {};
#endif
}

std::string_view DefaultModelSha256() { return MOCAPDB_DEFAULT_MODEL_SHA256; }

Result<std::int64_t> RegisterDefaultModel(Library* library, bool* existed) {
  if (existed != nullptr) *existed = false;
  const std::string_view bytes = DefaultModelBytes();
  if (bytes.empty()) {
    return NotFound(
        "this mocapdb was built without a shipped model "
        "(models/default.mkf)");
  }
  Result<std::unique_ptr<KeyframeModel>> model =
      KeyframeModel::FromBytes(bytes, "the shipped default model");
  if (!model.ok()) return model.status();
  // What RegisterModel would store, to find an earlier copy of it.
  const std::string stored = (*model)->ToBytes();
  Result<std::vector<ModelRecord>> models = library->ListModels();
  if (!models.ok()) return models.status();
  for (const ModelRecord& r : *models) {
    if (r.bytes != static_cast<std::int64_t>(stored.size())) continue;
    Result<std::string> b = library->ModelBytes(r.id);
    if (!b.ok()) return b.status();
    if (*b == stored) {
      if (existed != nullptr) *existed = true;
      return r.id;
    }
  }
  return RegisterModel(library, **model, kDefaultModelName);
}

Result<std::optional<std::int64_t>> EnsureDefaultModel(Library* library,
                                                       std::string* note) {
  const std::string_view bytes = DefaultModelBytes();
  if (bytes.empty()) return std::optional<std::int64_t>();
  Result<std::vector<ModelRecord>> models = library->ListModels();
  if (!models.ok()) return models.status();
  if (!models->empty()) return std::optional<std::int64_t>();
  Result<std::int64_t> id = RegisterDefaultModel(library);
  if (!id.ok()) return id.status();
  if (Status s = library->SetActiveModel(*id); !s.ok()) return s;
  if (note != nullptr) {
    *note =
        "the library had no model: registered the shipped default model "
        "as model " +
        std::to_string(*id) +
        " and made it active (mocapdb train --db trains one of its own)";
  }
  return std::optional<std::int64_t>(*id);
}

}  // namespace mocapdb
