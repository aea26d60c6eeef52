// The shipped default model: models/default.mkf (trained by
// scripts/train-default-model.sh, its report beside it), compiled into the
// binary so that a new library can be ingested and queried at once.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "engine/base/status.h"
#include "engine/store/library.h"

namespace mocapdb {

// The model file's bytes; empty when the build had no models/default.mkf.
std::string_view DefaultModelBytes();
// Its SHA-256 (hex), as the build saw it; empty without a model.
std::string_view DefaultModelSha256();

// The name the shipped model is registered under.
inline constexpr const char* kDefaultModelName = "default (shipped)";

// Registers the shipped model in the library (not made active) and returns
// its id: how a library whose models an upgrade refuses gets going again.
// A library that holds it already (the same bytes) keeps that one: its id
// is returned and *existed set. An error when the build ships no model.
Result<std::int64_t> RegisterDefaultModel(Library* library,
                                          bool* existed = nullptr);

// A library with no model at all gets the shipped one, registered and made
// active; returns its id (and says so in *note). A library that has a
// model of its own, active or not, is left as it is (nullopt), as is any
// library when the build ships no model.
Result<std::optional<std::int64_t>> EnsureDefaultModel(Library* library,
                                                       std::string* note);

}  // namespace mocapdb
