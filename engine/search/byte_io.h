// Little-endian byte packing for the search structures' serialised forms.
// A reader never trusts a count it reads: it is bounded by the bytes left.
#pragma once

#include <cstdint>
#include <cstring>
#include <string>
#include <string_view>
#include <vector>

namespace mocapdb::search {

class ByteWriter {
 public:
  template <typename T>
  void Put(const T& v) {
    out.append(reinterpret_cast<const char*>(&v), sizeof v);
  }
  // A uint64 count, then the elements.
  template <typename T>
  void PutArray(const std::vector<T>& v) {
    Put<std::uint64_t>(v.size());
    if (!v.empty())
      out.append(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T));
  }
  std::string out;
};

class ByteReader {
 public:
  explicit ByteReader(std::string_view in) : in_(in) {}
  template <typename T>
  bool Get(T* v) {
    if (in_.size() - at_ < sizeof *v) return false;
    std::memcpy(v, in_.data() + at_, sizeof *v);
    at_ += sizeof *v;
    return true;
  }
  template <typename T>
  bool GetArray(std::vector<T>* v) {
    std::uint64_t n;
    if (!Get(&n) || n > (in_.size() - at_) / sizeof(T)) return false;
    v->resize(n);
    if (n > 0) std::memcpy(v->data(), in_.data() + at_, n * sizeof(T));
    at_ += n * sizeof(T);
    return true;
  }
  std::string_view Rest() const { return in_.substr(at_); }

 private:
  std::string_view in_;
  std::size_t at_ = 0;
};

}  // namespace mocapdb::search
