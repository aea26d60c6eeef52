#include "indexer/ingest.h"

#include <chrono>
#include <condition_variable>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <regex>
#include <set>
#include <thread>

#include "engine/base/progress.h"
#include "engine/motion/bvh_reader.h"
#include "engine/search/space_index.h"
#include "indexer/default_model.h"
#include "indexer/ingest_stages.h"
#include "indexer/train.h"

namespace fs = std::filesystem;

namespace mocapdb {
namespace {

// Lines of a cfg/<key>_label.txt, with a prefix shared by all of them (up to
// and including its last '_') removed. Cached: every take of a folder reads
// the same file.
std::vector<std::string> LabelNames(const fs::path& file) {
  static std::mutex mu;
  static std::map<std::string, std::vector<std::string>> cache;
  std::lock_guard<std::mutex> lock(mu);
  auto it = cache.find(file.string());
  if (it != cache.end()) return it->second;
  std::vector<std::string> lines;
  std::ifstream in(file);
  std::string line;
  while (lines.size() < 100000 && std::getline(in, line)) {
    while (!line.empty() && (line.back() == '\r' || line.back() == ' '))
      line.pop_back();
    lines.push_back(line);
  }
  while (!lines.empty() && lines.back().empty()) lines.pop_back();
  if (lines.size() > 1) {
    std::string prefix = lines[0];
    for (const std::string& l : lines) {
      std::size_t k = 0;
      while (k < prefix.size() && k < l.size() && prefix[k] == l[k]) ++k;
      prefix.resize(k);
    }
    const std::size_t cut = prefix.rfind('_');
    if (cut != std::string::npos) {
      for (std::string& l : lines) l = l.substr(cut + 1);
    }
  }
  cache[file.string()] = lines;
  return lines;
}

fs::path FindLabelFile(const fs::path& bvh, const std::string& key) {
  fs::path dir = bvh.parent_path();
  for (int up = 0; up < 3; ++up) {
    const fs::path candidate = dir / "cfg" / (key + "_label.txt");
    std::error_code ec;
    if (fs::is_regular_file(candidate, ec)) return candidate;
    if (!dir.has_parent_path() || dir.parent_path() == dir) break;
    dir = dir.parent_path();
  }
  return {};
}

std::string AbsolutePath(const std::string& p) {
  std::error_code ec;
  fs::path a = fs::absolute(p, ec);
  return ec ? p : a.lexically_normal().string();
}

}  // namespace

Result<OnChange> ParseOnChange(const std::string& s) {
  if (s == "replace") return OnChange::kReplace;
  if (s == "skip") return OnChange::kSkip;
  if (s == "keep-both") return OnChange::kKeepBoth;
  return InvalidArgument(
      "--on-change must be replace, skip or keep-both, not '" + s + "'");
}

std::vector<Label> SidecarLabels(const std::string& bvh_path,
                                 std::vector<std::string>* warnings) {
  std::vector<Label> labels;
  fs::path sidecar = bvh_path;
  sidecar.replace_extension(".json");
  std::error_code ec;
  if (!fs::is_regular_file(sidecar, ec)) return labels;
  if (fs::file_size(sidecar, ec) > (1 << 20)) {
    warnings->push_back(sidecar.string() + ": sidecar over 1 MB; ignored");
    return labels;
  }
  std::ifstream in(sidecar, std::ios::binary);
  const std::string text((std::istreambuf_iterator<char>(in)),
                         std::istreambuf_iterator<char>());
  const nlohmann::json j = nlohmann::json::parse(text, nullptr, false);
  if (!j.is_object()) {
    warnings->push_back(sidecar.string() +
                        ": not a JSON object; no labels taken from it");
    return labels;
  }
  for (const auto& [key, v] : j.items()) {
    if (v.is_string()) {
      labels.push_back({key, v.get<std::string>()});
    } else if (v.is_number_integer()) {
      const fs::path file = FindLabelFile(bvh_path, key);
      const long long index = v.get<long long>();
      const std::vector<std::string> names =
          file.empty() ? std::vector<std::string>() : LabelNames(file);
      if (index >= 0 && index < static_cast<long long>(names.size()) &&
          !names[index].empty()) {
        labels.push_back({key, names[index]});
      } else {
        warnings->push_back(
            sidecar.string() + ": " + key + " = " + std::to_string(index) +
            (file.empty() ? " but no cfg/" + key + "_label.txt was found"
                          : " is not a line of " + file.string()) +
            "; label kept as a number");
        labels.push_back({key, std::to_string(index)});
      }
    } else if (v.is_array()) {
      for (const auto& e : v) {
        if (e.is_string()) labels.push_back({key, e.get<std::string>()});
      }
    }
  }
  return labels;
}

Result<NameLabeler> NameLabeler::Create(const std::string& spec) {
  NameLabeler l;
  std::string pattern = spec;
  static const std::regex kKeys(
      R"(^([A-Za-z_][A-Za-z0-9_]*(,[A-Za-z_][A-Za-z0-9_]*)*)=)");
  std::smatch m;
  if (std::regex_search(spec, m, kKeys)) {
    std::string keys = m[1].str();
    pattern = spec.substr(m[0].length());
    std::size_t start = 0;
    while (true) {
      const std::size_t comma = keys.find(',', start);
      l.keys_.push_back(keys.substr(start, comma - start));
      if (comma == std::string::npos) break;
      start = comma + 1;
    }
  }
  try {
    l.regex_ = std::make_shared<const std::regex>(pattern);
  } catch (const std::regex_error& e) {
    return InvalidArgument("--label-from-name: '" + pattern +
                           "' is not a valid regular expression (" + e.what() +
                           ")");
  }
  return l;
}

std::vector<Label> NameLabeler::Labels(const std::string& stem) const {
  std::vector<Label> out;
  if (!regex_) return out;
  const auto& re = *static_cast<const std::regex*>(regex_.get());
  std::smatch m;
  if (!std::regex_search(stem, m, re)) return out;
  for (std::size_t g = 1; g < m.size(); ++g) {
    if (!m[g].matched || m[g].length() == 0) continue;
    const std::string key = g - 1 < keys_.size() ? keys_[g - 1] : "name";
    out.push_back({key, m[g].str()});
  }
  if (m.size() == 1 && m[0].length() > 0) out.push_back({"name", m[0].str()});
  return out;
}

std::string ClipContentHash(const std::string& file_hash, MotionFormat format,
                            std::size_t index, const std::string& clip) {
  if (format == MotionFormat::kBvh) return file_hash;
  return ContentHash(file_hash + "#" + std::to_string(index) + "#" + clip);
}

namespace ingest_stages {

Result<std::vector<std::string>> CollectFiles(const IngestOptions& opt,
                                              IngestReport* report) {
  std::vector<std::string> missing;
  Result<std::vector<std::string>> files =
      CollectMotionFiles(opt.paths, &missing, &report->other_files);
  if (!files.ok()) return files.status();
  for (const std::string& m : missing) {
    report->failures.push_back({m, m + ": no such file or folder"});
  }
  report->failed = static_cast<int>(missing.size());
  report->files = static_cast<int>(files->size());
  return files;
}

Result<RunContext> OpenRun(Library* library, const IngestOptions& opt,
                           IngestReport* report) {
  RunContext run;
  run.options = &opt;
  if (!opt.label_from_name.empty()) {
    Result<NameLabeler> l = NameLabeler::Create(opt.label_from_name);
    if (!l.ok()) return l.status();
    run.labeler = std::move(l).value();
  }
  if (opt.encode && opt.use_default_model) {
    std::string note;
    Result<std::optional<std::int64_t>> added =
        EnsureDefaultModel(library, &note);
    if (!added.ok()) return added.status();
    if (*added) report->notes.push_back({library->path(), note});
  }
  if (opt.encode) {
    Result<std::optional<std::int64_t>> active = library->ActiveModel();
    if (!active.ok()) return active.status();
    if (*active) {
      Result<std::unique_ptr<KeyframeModel>> m =
          LoadLibraryModel(*library, **active);
      if (!m.ok()) return m.status();
      run.model = std::move(m).value();
      report->model_id = *active;
    }
  }
  Result<std::int64_t> session = library->EnsureSession(opt.session);
  if (!session.ok()) return session.status();
  run.session_id = *session;
  Result<KnownFiles> known = library->LoadKnownFiles();
  if (!known.ok()) return known.status();
  run.known = std::move(known).value();
  TakeFilter f;
  f.session = opt.session.name;
  Result<std::vector<TakeInfo>> in_session = library->ListTakes(f);
  if (!in_session.ok()) return in_session.status();
  for (const TakeInfo& t : *in_session) run.names.insert(t.name);
  return run;
}

Parsed ReadAndPlan(const RunContext& run, const std::string& path,
                   std::string* bytes) {
  const IngestOptions& opt = *run.options;
  Parsed p;
  p.path = path;
  p.abs_path = AbsolutePath(path);
  Result<std::string> read = ReadFileToString(path);
  if (!read.ok()) {
    p.kind = Parsed::Kind::kFailed;
    p.message = read.status().message();
    return p;
  }
  *bytes = std::move(read).value();
  p.bytes = static_cast<std::int64_t>(bytes->size());
  p.hash = ContentHash(*bytes);
  // As ReadMotionFile decides: by the bytes, then by the extension.
  std::optional<MotionFormat> format =
      SniffFormat(std::string_view(*bytes).substr(0, 4096));
  if (!format) format = FormatFromExtension(path);
  p.format = format.value_or(MotionFormat::kBvh);
  p.format_known = format.has_value();
  p.kind = Parsed::Kind::kReady;
  if (auto it = run.known.take_by_hash.find(p.hash);
      it != run.known.take_by_hash.end()) {
    p.kind = Parsed::Kind::kDuplicate;
    p.existing_take = it->second;
    return p;
  }
  // A clip file's bytes already in the library: its clips are checked one by
  // one once parsed (all in: a duplicate file; some missing: they go in).
  if (run.known.take_by_source_hash.count(p.hash)) return p;
  if (auto it = run.known.takes_by_path.find(p.abs_path);
      it != run.known.takes_by_path.end()) {
    if (opt.on_change == OnChange::kSkip) {
      p.kind = Parsed::Kind::kChangedKept;
      p.existing_take = it->second.back().take_id;
      return p;
    }
    if (opt.on_change == OnChange::kReplace) {
      p.replaces = true;
      // In id order: the newest take of each clip name is the one replaced.
      for (const KnownFiles::AtPath& at : it->second)
        p.old_clips[at.clip_name] = at;
    }
  }
  return p;
}

namespace {

// A reader's "this file holds no motion" (a skeleton without animation, or
// every clip skipped): a note, not a failure.
bool HoldsNoMotion(const Status& s) {
  const std::string& m = s.message();
  // engine/io/scene_clips.cc: "FILE: a skeleton of N joints and no
  // animation[ with keys over 0.5 s or more]; NOTES".
  return s.code() == StatusCode::kUnsupported &&
         m.find("joints and no animation") != std::string::npos;
}

}  // namespace

void ParseAndEncode(const RunContext& run, const std::string& bytes,
                    Parsed* p) {
  const IngestOptions& opt = *run.options;
  const std::string& path = p->path;
  MotionReadOptions read_options = opt.read_options;
  // A .gltf's external buffers sit beside it, as ReadMotionFile looks.
  if (read_options.base_dir.empty()) {
    const fs::path dir = fs::path(path).parent_path();
    read_options.base_dir = dir.empty() ? "." : dir.string();
  }
  Result<MotionFile> file = ParseMotionBytes(
      bytes, path, p->format_known ? std::optional(p->format) : std::nullopt,
      read_options);
  if (!file.ok()) {
    if (HoldsNoMotion(file.status())) {
      std::string why = file.status().message();
      if (why.rfind(path + ": ", 0) == 0) why = why.substr(path.size() + 2);
      p->notes.push_back(why + "; nothing to ingest");
      p->kind = Parsed::Kind::kReady;  // with no clips
      return;
    }
    p->kind = Parsed::Kind::kFailed;
    p->message = file.status().message();
    return;
  }
  AddClips(run, std::move(file).value(), p);
}

void AddClips(const RunContext& run, MotionFile file, Parsed* p) {
  const IngestOptions& opt = *run.options;
  const std::string& path = p->path;
  p->format = file.format;
  p->format_detail = file.format_detail;
  for (std::string& w : file.warnings) p->warnings.push_back(std::move(w));
  // A note's item names the file; the readers' own prefix is dropped.
  for (std::string& n : file.notes)
    p->notes.push_back(n.rfind(path + ": ", 0) == 0 ? n.substr(path.size() + 2)
                                                    : n);
  p->labels = SidecarLabels(path, &p->warnings);
  for (Label& l : run.labeler.Labels(fs::path(path).stem().string()))
    p->labels.push_back(std::move(l));
  const std::string file_name = fs::path(path).filename().string();
  std::set<std::string> matched;
  for (std::size_t i = 0; i < file.clips.size(); ++i) {
    MotionClip& clip = file.clips[i];
    ParsedClip c;
    c.clip_name = clip.name;
    c.take_name = ClipTakeName(file_name, p->format, clip.name);
    c.hash = ClipContentHash(p->hash, p->format, i, clip.name);
    const std::string where =
        p->format == MotionFormat::kBvh ? path : path + "#" + clip.name;
    if (p->replaces) {
      if (auto it = p->old_clips.find(clip.name); it != p->old_clips.end()) {
        c.replaces = it->second.take_id;
        if (it->second.session_id == run.session_id)
          c.replaced_name = it->second.name;
        matched.insert(clip.name);
      }
    }
    if (auto it = run.known.take_by_hash.find(c.hash);
        it != run.known.take_by_hash.end()) {
      c.duplicate_of = it->second;
      p->clips.push_back(std::move(c));
      continue;
    }
    Result<SkeletonMapping> mapping = MapSkeleton(clip.motion, opt.map_options);
    if (mapping.ok()) {
      c.mapping = std::move(*mapping);
    } else if (mapping.status().code() == StatusCode::kInvalidArgument &&
               !opt.map_options.override_map.empty()) {
      // A --skeleton-map that does not fit this file is the user's error.
      p->kind = Parsed::Kind::kFailed;
      p->message = where + ": " + mapping.status().message();
      return;
    } else {
      c.mapping_problem = mapping.status().message();
      c.other_skeleton = true;
      p->warnings.push_back(where +
                            ": stored but not encodable: " + c.mapping_problem);
    }
    if (run.model && c.mapping) {
      Result<TakeEncoding> e =
          EncodeTake(*run.model, clip.motion, *c.mapping, opt.stride_s);
      if (!e.ok()) {
        p->kind = Parsed::Kind::kFailed;
        p->message = where + ": encoding failed: " + e.status().message();
        return;
      }
      c.encoding = std::move(e).value();
    }
    c.storable = MakeStorable(clip.motion);
    c.motion = std::move(clip.motion);
    p->clips.push_back(std::move(c));
  }
  for (const auto& [name, at] : p->old_clips)
    if (!matched.count(name)) p->removes.push_back(at.take_id);
  p->kind = Parsed::Kind::kReady;
}

Parsed ProcessFile(const RunContext& run, const std::string& path) {
  std::string bytes;
  Parsed p = ReadAndPlan(run, path, &bytes);
  if (p.kind == Parsed::Kind::kReady) ParseAndEncode(run, bytes, &p);
  return p;
}

Status WriteParsed(Library* library, RunContext* run, int file_index,
                   Parsed* pp, WriterState* state, IngestReport* report) {
  const IngestOptions& opt = *run->options;
  Parsed& p = *pp;
  for (const std::string& w : p.warnings) report->notes.push_back({p.path, w});
  for (const std::string& n : p.notes) {
    report->notes.push_back({p.path, n});
    if (n.find("nothing to ingest") == std::string::npos)
      ++report->skipped_clips;
  }
  auto duplicate_of = [&](const std::string& what, std::int64_t take,
                          const char* where) {
    ++report->duplicates;
    report->duplicates_of.push_back(
        {what, "same content as take " + std::to_string(take) + where});
  };
  switch (p.kind) {
    case Parsed::Kind::kFailed:
      ++report->failed;
      report->failures.push_back({p.path, p.message});
      return Status::Ok();
    case Parsed::Kind::kDuplicate:
      duplicate_of(p.path, *p.existing_take, " already in the library");
      return Status::Ok();
    case Parsed::Kind::kChangedKept:
      ++report->changed_kept;
      report->notes.push_back(
          {p.path, "changed since it was ingested as take " +
                       std::to_string(*p.existing_take) +
                       "; kept the library's version (--on-change skip)"});
      return Status::Ok();
    case Parsed::Kind::kReady:
      break;
  }
  std::vector<std::int64_t> removes = std::move(p.removes);
  bool bytes_counted = false;
  for (ParsedClip& c : p.clips) {
    const std::string what =
        p.format == MotionFormat::kBvh ? p.path : p.path + "#" + c.clip_name;
    if (c.duplicate_of) {
      duplicate_of(what, *c.duplicate_of, " already in the library");
      continue;
    }
    if (auto it = state->hashes_this_run.find(c.hash);
        it != state->hashes_this_run.end()) {
      duplicate_of(what, it->second, " ingested earlier in this run");
      continue;
    }
    const std::string alternative = c.take_name + "~" + c.hash.substr(0, 8);
    std::string name = c.take_name;
    // A replaced take of this session frees its own name, no other.
    if (run->names.count(name) && c.replaced_name != name) name = alternative;
    NewTake t;
    t.session_id = run->session_id;
    t.name = name;
    t.name_if_taken = alternative;
    t.source_path = p.abs_path;
    t.content_hash = c.hash;
    t.source_bytes = p.bytes;
    t.source_format = std::string(MotionFormatName(p.format));
    t.source_detail = p.format_detail;
    t.clip_name = c.clip_name;
    t.source_hash = p.hash;
    t.sampled_fps = c.motion->fps;
    t.motion = &*c.motion;
    t.storable = &c.storable;
    t.labels = p.labels;
    if (p.format != MotionFormat::kBvh)
      t.labels.push_back({"clip", c.clip_name});
    if (c.mapping) t.mapping = &*c.mapping;
    t.mapping_problem = c.mapping_problem;
    t.replaces_take = c.replaces;
    // The old clips the file no longer holds go with its first new take.
    t.removes_takes = removes;
    if (c.encoding) {
      t.model_id = report->model_id;
      t.encoding = &*c.encoding;
    }
    const auto w0 = std::chrono::steady_clock::now();
    Result<std::int64_t> id = library->InsertTake(t);
    report->write_seconds +=
        std::chrono::duration<double>(std::chrono::steady_clock::now() - w0)
            .count();
    if (id.status().code() == StatusCode::kAlreadyExists) {
      // Another writer stored the same bytes after this run started.
      ++report->duplicates;
      report->duplicates_of.push_back({what, id.status().message() +
                                                 " (stored by another writer "
                                                 "during this run)"});
      continue;
    }
    if (!id.ok()) return id.status();
    if (!removes.empty()) {
      report->removed += static_cast<int>(removes.size());
      for (const auto& [clip, at] : p.old_clips) {
        if (std::find(removes.begin(), removes.end(), at.take_id) ==
            removes.end())
          continue;
        report->notes.push_back(
            {p.path, "clip '" + clip + "' is no longer in the file: take " +
                         std::to_string(at.take_id) + " (" + at.name +
                         ") removed"});
      }
      removes.clear();
    }
    run->names.insert(name);
    state->hashes_this_run[c.hash] = *id;
    if (opt.after_commit) opt.after_commit(file_index, *id);
    ++report->ingested;
    if (c.replaces) ++report->replaced;
    report->frames += c.motion->num_frames;
    if (!bytes_counted) report->bytes += p.bytes;
    bytes_counted = true;
    if (c.encoding) {
      ++report->encoded;
      if (c.encoding->num_windows() == 0) ++report->too_short;
      report->windows += c.encoding->num_windows();
    }
    if (c.other_skeleton) ++report->other_skeleton;
    // The motion is in the library: free it before the next clip.
    c.motion.reset();
    c.storable = {};
    c.encoding.reset();
  }
  if (!removes.empty()) {
    report->notes.push_back(
        {p.path, std::to_string(removes.size()) +
                     " clip(s) no longer in the file were kept: no new take "
                     "of the file went in"});
  }
  return Status::Ok();
}

Status UpdateIndexes(Library* library, const RunContext& run,
                     IngestReport* report) {
  if (!run.model || !run.options->update_indexes ||
      (report->windows == 0 && report->replaced == 0 && report->removed == 0)) {
    return Status::Ok();
  }
  const auto ti = std::chrono::steady_clock::now();
  Result<std::vector<std::string>> notes = search::UpdateSearchIndexes(
      *library, *report->model_id, run.model->Codebook(),
      search::IndexOptions{});
  if (!notes.ok()) return notes.status();
  report->index_notes = std::move(*notes);
  report->index_seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - ti)
          .count();
  return Status::Ok();
}

}  // namespace ingest_stages

Result<IngestReport> Ingest(Library* library, const IngestOptions& opt) {
  using namespace ingest_stages;
  const auto t0 = std::chrono::steady_clock::now();
  IngestReport report;
  if (opt.session.name.empty())
    return InvalidArgument("--session NAME is required");
  if (opt.paths.empty())
    return InvalidArgument("give files or folders to ingest");
  // Options are checked before the library is touched.
  if (!opt.label_from_name.empty()) {
    Result<NameLabeler> l = NameLabeler::Create(opt.label_from_name);
    if (!l.ok()) return l.status();
  }
  Result<std::vector<std::string>> files_r = CollectFiles(opt, &report);
  if (!files_r.ok()) return files_r.status();
  const std::vector<std::string> files = std::move(files_r).value();
  Result<RunContext> run_r = OpenRun(library, opt, &report);
  if (!run_r.ok()) return run_r.status();
  RunContext run = std::move(run_r).value();
  const int threads = std::max(1, opt.threads);
  // Workers encode a take each; the model's own data parallelism would only
  // oversubscribe the cores.
  SetModelThreads(1);

  // Workers claim files in order and run at most `ahead` files past the
  // writer, so memory stays bounded; the writer commits in file order.
  const int n = static_cast<int>(files.size());
  const int ahead = 2 * threads + 2;
  std::mutex mu;
  std::condition_variable cv;
  std::map<int, Parsed> ready;
  int next_claim = 0, written = 0;
  bool stop = false;
  auto worker = [&]() {
    while (true) {
      int i;
      {
        std::unique_lock<std::mutex> lock(mu);
        cv.wait(lock, [&] {
          return stop || next_claim >= n || next_claim < written + ahead;
        });
        if (stop || next_claim >= n) return;
        i = next_claim++;
      }
      Parsed p = ProcessFile(run, files[i]);
      std::lock_guard<std::mutex> lock(mu);
      ready.emplace(i, std::move(p));
      cv.notify_all();
    }
  };
  std::vector<std::thread> pool;
  for (int t = 0; t < threads; ++t) pool.emplace_back(worker);

  ProgressBar bar("ingest", n, "files", opt.progress && StderrIsTerminal());
  WriterState state;
  Status fatal;
  for (int i = 0; i < n && fatal.ok(); ++i) {
    Parsed p;
    {
      std::unique_lock<std::mutex> lock(mu);
      cv.wait(lock, [&] { return ready.count(i) > 0; });
      p = std::move(ready.at(i));
      ready.erase(i);
      written = i + 1;
      cv.notify_all();
    }
    fatal = WriteParsed(library, &run, i, &p, &state, &report);
    const double secs =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0)
            .count();
    char status[128];
    std::snprintf(status, sizeof status, "| %lld frames, %.0f frames/s",
                  static_cast<long long>(report.frames),
                  report.frames / std::max(secs, 1e-9));
    bar.Update(i + 1, status);
  }
  {
    std::lock_guard<std::mutex> lock(mu);
    stop = true;
    cv.notify_all();
  }
  for (std::thread& t : pool) t.join();
  bar.Finish();
  if (!fatal.ok()) return fatal;
  if (Status s = UpdateIndexes(library, run, &report); !s.ok()) return s;
  report.seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0)
          .count();
  return report;
}

}  // namespace mocapdb
