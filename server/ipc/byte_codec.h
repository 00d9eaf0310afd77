// Little-endian fields for the ring messages and the stream header (docs/ipc.md,
// docs/stream-protocol.md): fixed-offset stores and loads, and an appending writer with a
// bounds-checked reader for variable-length messages. The host must be little-endian (asserted),
// which every platform holocap builds for is; the bytes are then the in-memory representation.
//
// Example usage:
//   std::string out(kHeaderBytes, '\0');
//   StoreLe<uint64_t>(m.frame_id, out.data() + 8);
//   const uint64_t id = LoadLe<uint64_t>(in.data() + 8);
//
//   ByteWriter w;  w.Put<uint32_t>(n);  w.PutString(name);  std::string bytes = w.Take();
//   ByteReader r(bytes);  uint32_t n;  std::string name;
//   if (!r.Get(&n) || !r.GetString(kMaxName, &name)) return DataLossError(...);
#pragma once

#include <bit>
#include <cstdint>
#include <cstring>
#include <string>
#include <string_view>
#include <type_traits>

namespace holocap::server::ipc {

static_assert(std::endian::native == std::endian::little, "holocap's wire formats are little-endian");

template <class T>
void StoreLe(T value, char* out) {
  static_assert(std::is_trivially_copyable_v<T>);
  std::memcpy(out, &value, sizeof(T));
}

template <class T>
T LoadLe(const char* in) {
  static_assert(std::is_trivially_copyable_v<T>);
  T value;
  std::memcpy(&value, in, sizeof(T));
  return value;
}

class ByteWriter {
 public:
  template <class T>
  void Put(T value) {
    char b[sizeof(T)];
    StoreLe(value, b);
    out_.append(b, sizeof(T));
  }
  void PutBytes(std::string_view bytes) { out_.append(bytes); }
  // A u32 length, then the bytes.
  void PutString(std::string_view s) {
    Put<uint32_t>(static_cast<uint32_t>(s.size()));
    out_.append(s);
  }
  size_t size() const { return out_.size(); }
  std::string Take() { return std::move(out_); }

 private:
  std::string out_;
};

// Every Get returns false (and consumes nothing) when the input is too short.
class ByteReader {
 public:
  explicit ByteReader(std::string_view in) : in_(in) {}
  template <class T>
  bool Get(T* value) {
    if (in_.size() - pos_ < sizeof(T)) return false;
    *value = LoadLe<T>(in_.data() + pos_);
    pos_ += sizeof(T);
    return true;
  }
  // A u32 length (at most `max_bytes`), then the bytes.
  bool GetString(uint32_t max_bytes, std::string* s) {
    uint32_t n = 0;
    if (in_.size() - pos_ < sizeof(n)) return false;
    n = LoadLe<uint32_t>(in_.data() + pos_);
    if (n > max_bytes || in_.size() - pos_ - sizeof(n) < n) return false;
    pos_ += sizeof(n);
    s->assign(in_.substr(pos_, n));
    pos_ += n;
    return true;
  }
  bool AtEnd() const { return pos_ == in_.size(); }
  size_t pos() const { return pos_; }

 private:
  std::string_view in_;
  size_t pos_ = 0;
};

}  // namespace holocap::server::ipc
