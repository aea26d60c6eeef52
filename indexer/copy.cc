#include "indexer/copy.h"

#include <chrono>
#include <map>
#include <set>

#include "engine/base/progress.h"

namespace mocapdb {
namespace {

std::string Where(const Library& lib) { return lib.path(); }

// What `to` holds must be a part of `from`, id for id.
Status CheckTargetIsAPartOf(const Library& from, const Library& to,
                            const std::vector<SessionInfo>& from_sessions,
                            const std::vector<ModelRecord>& from_models,
                            const std::vector<TakeInfo>& from_takes,
                            const std::vector<TakeInfo>& to_takes) {
  const std::string not_a_copy = Where(to) +
                                 " is not empty and not a copy of " +
                                 Where(from) + "; copy into an empty library: ";
  Result<std::vector<SessionInfo>> to_sessions = to.ListSessions();
  if (!to_sessions.ok()) return to_sessions.status();
  std::map<std::int64_t, std::string> session_name;
  for (const SessionInfo& s : from_sessions) session_name[s.id] = s.name;
  for (const SessionInfo& s : *to_sessions) {
    auto it = session_name.find(s.id);
    if (it == session_name.end() || it->second != s.name) {
      return InvalidArgument(not_a_copy + "its session " +
                             std::to_string(s.id) + " (" + s.name +
                             ") is not the source's");
    }
  }
  Result<std::vector<ModelRecord>> to_models = to.ListModels();
  if (!to_models.ok()) return to_models.status();
  std::map<std::int64_t, const ModelRecord*> model;
  for (const ModelRecord& m : from_models) model[m.id] = &m;
  for (const ModelRecord& m : *to_models) {
    auto it = model.find(m.id);
    if (it == model.end() || it->second->name != m.name ||
        it->second->created_at != m.created_at ||
        it->second->bytes != m.bytes) {
      return InvalidArgument(not_a_copy + "its model " + std::to_string(m.id) +
                             " (" + m.name + ") is not the source's");
    }
  }
  std::map<std::int64_t, std::string> hash;
  for (const TakeInfo& t : from_takes) hash[t.id] = t.content_hash;
  for (const TakeInfo& t : to_takes) {
    auto it = hash.find(t.id);
    if (it == hash.end() || it->second != t.content_hash) {
      return InvalidArgument(not_a_copy + "its take " + std::to_string(t.id) +
                             " (" + t.session + "/" + t.name +
                             ") is not the source's");
    }
  }
  return Status::Ok();
}

std::int64_t EncodingBytes(const StoredEncoding& e) {
  std::int64_t n = 0;
  for (const StoredWindow& w : e.windows)
    n += w.times.size() + w.latents.size() + (w.codes ? w.codes->size() : 0);
  return n;
}

}  // namespace

Result<CopyReport> CopyLibrary(const Library& from, Library* to,
                               const CopyOptions& options) {
  const auto t0 = std::chrono::steady_clock::now();
  CopyReport report;
  Result<std::vector<SessionInfo>> sessions = from.ListSessions();
  if (!sessions.ok()) return sessions.status();
  Result<std::vector<ModelRecord>> models = from.ListModels();
  if (!models.ok()) return models.status();
  Result<std::vector<TakeInfo>> takes = from.ListTakes();
  if (!takes.ok()) return takes.status();
  Result<std::vector<TakeInfo>> present = to->ListTakes();
  if (!present.ok()) return present.status();
  if (Status s =
          CheckTargetIsAPartOf(from, *to, *sessions, *models, *takes, *present);
      !s.ok())
    return s;

  // Sessions and models first: takes and windows refer to them.
  for (const SessionInfo& s : *sessions) {
    if (Status st = to->WriteStoredSession(s); !st.ok()) return st;
    ++report.sessions;
  }
  std::set<std::int64_t> to_models;
  Result<std::vector<ModelRecord>> to_list = to->ListModels();
  if (!to_list.ok()) return to_list.status();
  for (const ModelRecord& m : *to_list) to_models.insert(m.id);
  for (const ModelRecord& m : *models) {
    ++report.models;
    if (to_models.count(m.id)) continue;
    Result<std::string> bytes = from.ModelBytes(m.id);
    if (!bytes.ok()) return bytes.status();
    if (Status st = to->WriteStoredModel(m, *bytes); !st.ok()) return st;
    report.bytes += static_cast<std::int64_t>(bytes->size());
  }

  std::map<std::int64_t, std::set<std::int64_t>> have;  // take -> models
  for (const TakeInfo& t : *present)
    have[t.id].insert(t.encoded_by.begin(), t.encoded_by.end());
  // In id order: an interrupted copy holds a prefix, mostly.
  std::vector<const TakeInfo*> order;
  for (const TakeInfo& t : *takes) order.push_back(&t);
  std::sort(order.begin(), order.end(),
            [](const TakeInfo* a, const TakeInfo* b) { return a->id < b->id; });
  ProgressBar bar("copy", static_cast<std::int64_t>(order.size()), "takes",
                  options.progress);
  std::int64_t done = 0;
  for (const TakeInfo* t : order) {
    auto it = have.find(t->id);
    std::vector<StoredEncoding> encodings;
    for (std::int64_t model_id : t->encoded_by) {
      if (it != have.end() && it->second.count(model_id)) continue;
      Result<StoredEncoding> e = from.ReadStoredEncoding(model_id, t->id);
      if (!e.ok()) return e.status();
      encodings.push_back(std::move(*e));
    }
    if (it == have.end()) {
      Result<StoredTake> stored = from.ReadStoredTake(t->id);
      if (!stored.ok()) return stored.status();
      if (Status st = to->WriteStoredTake(*stored, encodings); !st.ok())
        return st;
      ++report.takes_copied;
      report.bytes += static_cast<std::int64_t>(stored->motion.size());
    } else {
      ++report.takes_present;
      for (const StoredEncoding& e : encodings) {
        if (Status st = to->WriteStoredEncoding(e); !st.ok()) return st;
      }
    }
    for (const StoredEncoding& e : encodings) {
      ++report.encodings_copied;
      report.windows_copied += static_cast<std::int64_t>(e.windows.size());
      report.bytes += EncodingBytes(e);
    }
    if (options.after_take) options.after_take(t->id);
    bar.Update(++done, t->session + "/" + t->name);
  }
  bar.Finish();

  Result<std::optional<std::int64_t>> active = from.ActiveModel();
  if (!active.ok()) return active.status();
  if (*active) {
    if (Status st = to->SetActiveModel(**active); !st.ok()) return st;
  }
  report.seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0)
          .count();
  return report;
}

}  // namespace mocapdb
