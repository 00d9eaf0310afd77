// PLY codec written by hand: OpenMesh (the packaged mesh library) builds a half-edge mesh, and its
// add_face() and PLY reader reject non-manifold faces ("PolyMeshT::add_face: complex edge") and
// duplicate vertices to work around them (checked with three triangles sharing one edge: OpenMesh
// read 8 vertices instead of 5). Ground-truth meshes must keep every triangle and the exact vertex
// count and order, so holocap reads and writes PLY itself. Format: http://paulbourke.net/dataformats/ply/
#include "core/ply_io.h"
#include "core/file_io.h"


#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>
#include <string_view>
#include <vector>

namespace holocap {
namespace {

namespace fs = std::filesystem;

enum class PlyType { kInt8, kUint8, kInt16, kUint16, kInt32, kUint32, kFloat32, kFloat64 };

std::optional<PlyType> ParseType(std::string_view name) {
  if (name == "char" || name == "int8") return PlyType::kInt8;
  if (name == "uchar" || name == "uint8") return PlyType::kUint8;
  if (name == "short" || name == "int16") return PlyType::kInt16;
  if (name == "ushort" || name == "uint16") return PlyType::kUint16;
  if (name == "int" || name == "int32") return PlyType::kInt32;
  if (name == "uint" || name == "uint32") return PlyType::kUint32;
  if (name == "float" || name == "float32") return PlyType::kFloat32;
  if (name == "double" || name == "float64") return PlyType::kFloat64;
  return std::nullopt;
}

size_t TypeSize(PlyType t) {
  switch (t) {
    case PlyType::kInt8:
    case PlyType::kUint8: return 1;
    case PlyType::kInt16:
    case PlyType::kUint16: return 2;
    case PlyType::kInt32:
    case PlyType::kUint32:
    case PlyType::kFloat32: return 4;
    case PlyType::kFloat64: return 8;
  }
  return 0;
}

bool IsFloat(PlyType t) { return t == PlyType::kFloat32 || t == PlyType::kFloat64; }

struct Property {
  std::string name;
  PlyType type = PlyType::kFloat32;
  bool is_list = false;
  PlyType count_type = PlyType::kUint8;
};

struct Element {
  std::string name;
  int64_t count = 0;
  std::vector<Property> properties;
  int header_line = 0;
};

enum class Format { kAscii, kBinaryLittleEndian, kBinaryBigEndian };

struct Header {
  Format format = Format::kAscii;
  std::vector<Element> elements;
};

// Where each vertex attribute lives among the vertex element's properties (-1: absent).
struct VertexLayout {
  std::array<int, 3> position = {-1, -1, -1};
  std::array<int, 3> normal = {-1, -1, -1};
  std::array<int, 3> color = {-1, -1, -1};
};

std::vector<std::string_view> SplitWords(std::string_view line) {
  std::vector<std::string_view> words;
  size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && (line[i] == ' ' || line[i] == '\t' || line[i] == '\r')) ++i;
    size_t j = i;
    while (j < line.size() && line[j] != ' ' && line[j] != '\t' && line[j] != '\r') ++j;
    if (j > i) words.push_back(line.substr(i, j - i));
    i = j;
  }
  return words;
}

// Parses the header from the start of `data`; sets *body_offset to the first body byte.
Result<Header> ParseHeader(const std::string& path, std::string_view data, size_t* body_offset) {
  Header header;
  size_t pos = 0;
  int line_no = 0;
  bool saw_format = false;
  auto error = [&](const std::string& what) {
    return InvalidArgumentError(fmt::format("{}:{}: PLY header: {}", path, line_no, what));
  };
  while (true) {
    if (pos >= data.size())
      return InvalidArgumentError(fmt::format(
          "{}:{}: PLY header: no 'end_header' line before the end of the file (is this a PLY file?)", path,
          line_no));
    size_t eol = data.find('\n', pos);
    if (eol == std::string_view::npos) eol = data.size();
    std::string_view line = data.substr(pos, eol - pos);
    pos = std::min(eol + 1, data.size());
    ++line_no;
    const std::vector<std::string_view> w = SplitWords(line);
    if (line_no == 1) {
      if (w.size() != 1 || w[0] != "ply") return error("the first line must be 'ply' (is this a PLY file?)");
      continue;
    }
    if (w.empty()) continue;
    const std::string_view key = w[0];
    if (key == "comment" || key == "obj_info") continue;
    if (key == "end_header") break;
    if (key == "format") {
      if (w.size() != 3) return error("'format' expects 'format <ascii|binary_little_endian|binary_big_endian> 1.0'");
      if (w[1] == "ascii") header.format = Format::kAscii;
      else if (w[1] == "binary_little_endian") header.format = Format::kBinaryLittleEndian;
      else if (w[1] == "binary_big_endian") header.format = Format::kBinaryBigEndian;
      else return error(fmt::format("format '{}' is unknown (expected ascii, binary_little_endian or binary_big_endian)", w[1]));
      if (w[2] != "1.0") return error(fmt::format("format version '{}' is unsupported (expected 1.0)", w[2]));
      saw_format = true;
      continue;
    }
    if (key == "element") {
      if (w.size() != 3) return error("'element' expects 'element <name> <count>'");
      Element e;
      e.name = std::string(w[1]);
      e.header_line = line_no;
      auto [ptr, ec] = std::from_chars(w[2].data(), w[2].data() + w[2].size(), e.count);
      if (ec != std::errc() || ptr != w[2].data() + w[2].size() || e.count < 0)
        return error(fmt::format("element '{}': count '{}' is not a non-negative integer", e.name, w[2]));
      header.elements.push_back(std::move(e));
      continue;
    }
    if (key == "property") {
      if (header.elements.empty()) return error("'property' before any 'element' line");
      Element& e = header.elements.back();
      Property p;
      if (w.size() >= 2 && w[1] == "list") {
        if (w.size() != 5) return error("'property list' expects 'property list <count type> <item type> <name>'");
        p.is_list = true;
        p.name = std::string(w[4]);
        const auto ct = ParseType(w[2]);
        const auto it = ParseType(w[3]);
        if (!ct || IsFloat(*ct))
          return error(fmt::format("property '{}': list count type '{}' must be an integer type (uchar, int, ...)",
                                   p.name, w[2]));
        if (!it) return error(fmt::format("property '{}': unknown item type '{}' (expected char, uchar, short, "
                                          "ushort, int, uint, float or double)", p.name, w[3]));
        p.count_type = *ct;
        p.type = *it;
      } else {
        if (w.size() != 3) return error("'property' expects 'property <type> <name>'");
        p.name = std::string(w[2]);
        const auto t = ParseType(w[1]);
        if (!t) return error(fmt::format("property '{}': unknown type '{}' (expected char, uchar, short, ushort, "
                                         "int, uint, float or double)", p.name, w[1]));
        p.type = *t;
      }
      e.properties.push_back(std::move(p));
      continue;
    }
    return error(fmt::format("unknown keyword '{}' (expected format, element, property, comment or end_header)", key));
  }
  if (!saw_format) return error("'end_header' without a 'format' line");
  *body_offset = pos;
  return header;
}

// Reads the body values one element instance at a time, from ASCII lines or binary bytes.
class BodyReader {
 public:
  BodyReader(const std::string& path, std::string_view body, Format format, int first_line)
      : path_(path), body_(body), format_(format), line_no_(first_line) {}

  // Starts the next element instance (an ASCII line). False at the end of the data.
  bool BeginInstance() {
    if (format_ != Format::kAscii) return true;  // truncation shows up in Next()
    while (pos_ < body_.size()) {
      size_t eol = body_.find('\n', pos_);
      if (eol == std::string_view::npos) eol = body_.size();
      words_ = SplitWords(body_.substr(pos_, eol - pos_));
      pos_ = std::min(eol + 1, body_.size());
      ++line_no_;
      word_ = 0;
      if (!words_.empty()) return true;
    }
    return false;
  }

  // One scalar as a double. nullopt: truncated (binary) or too few values on the line (ASCII);
  // *bad_token is set for an ASCII token that is not a number.
  std::optional<double> Next(PlyType type, bool* bad_token) {
    if (format_ == Format::kAscii) {
      if (word_ >= words_.size()) return std::nullopt;
      const std::string_view token = words_[word_++];
      double v = 0;
      auto [ptr, ec] = std::from_chars(token.data(), token.data() + token.size(), v);
      if (ec != std::errc() || ptr != token.data() + token.size()) {
        *bad_token = true;
        return std::nullopt;
      }
      return v;
    }
    const size_t n = TypeSize(type);
    if (pos_ + n > body_.size()) return std::nullopt;
    std::array<unsigned char, 8> b{};
    std::memcpy(b.data(), body_.data() + pos_, n);
    pos_ += n;
    if ((format_ == Format::kBinaryBigEndian) != (std::endian::native == std::endian::big))
      std::reverse(b.begin(), b.begin() + n);
    switch (type) {
      case PlyType::kInt8: return static_cast<double>(std::bit_cast<int8_t>(b[0]));
      case PlyType::kUint8: return static_cast<double>(b[0]);
      case PlyType::kInt16: { int16_t v; std::memcpy(&v, b.data(), 2); return v; }
      case PlyType::kUint16: { uint16_t v; std::memcpy(&v, b.data(), 2); return v; }
      case PlyType::kInt32: { int32_t v; std::memcpy(&v, b.data(), 4); return v; }
      case PlyType::kUint32: { uint32_t v; std::memcpy(&v, b.data(), 4); return v; }
      case PlyType::kFloat32: { float v; std::memcpy(&v, b.data(), 4); return v; }
      case PlyType::kFloat64: { double v; std::memcpy(&v, b.data(), 8); return v; }
    }
    return std::nullopt;
  }

  // Remaining values on an ASCII line (extra values are an error: the header does not match).
  bool LineHasLeftovers() const { return format_ == Format::kAscii && word_ < words_.size(); }
  bool ascii() const { return format_ == Format::kAscii; }
  int line() const { return line_no_; }
  const std::string& path() const { return path_; }

 private:
  const std::string& path_;
  std::string_view body_;
  Format format_;
  size_t pos_ = 0;
  int line_no_;
  std::vector<std::string_view> words_;
  size_t word_ = 0;
};

Status ReadFileBytes(const std::string& path, std::string* bytes) {
  std::error_code ec;
  if (!fs::exists(path, ec))
    return NotFoundError(fmt::format("{}: no such PLY file (check the path)", path));
  if (fs::is_directory(path, ec)) return InvalidArgumentError(fmt::format("{}: is a directory, not a PLY file", path));
  std::ifstream in(path, std::ios::binary);
  if (!in) return NotFoundError(fmt::format("{}: cannot open: {}", path, std::strerror(errno)));
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) return DataLossError(fmt::format("{}: read error: {}", path, std::strerror(errno)));
  *bytes = std::move(ss).str();
  return OkStatus();
}

int FindProperty(const Element& e, std::string_view name) {
  for (size_t i = 0; i < e.properties.size(); ++i)
    if (e.properties[i].name == name && !e.properties[i].is_list) return static_cast<int>(i);
  return -1;
}

uint8_t ToColorByte(double v, PlyType type) {
  if (IsFloat(type)) v *= 255.0;  // float colours are 0..1 by convention
  return static_cast<uint8_t>(std::clamp(std::lround(v), 0l, 255l));
}

}  // namespace

Result<TriangleMesh> ReadPly(const std::string& path) {
  std::string bytes;
  HOLOCAP_RETURN_IF_ERROR(ReadFileBytes(path, &bytes));
  size_t body_offset = 0;
  HOLOCAP_ASSIGN_OR_RETURN(Header header, ParseHeader(path, bytes, &body_offset));
  const int header_lines = static_cast<int>(std::count(bytes.begin(), bytes.begin() + body_offset, '\n'));

  const Element* vertex = nullptr;
  const Element* face = nullptr;
  for (const Element& e : header.elements) {
    if (e.name == "vertex") vertex = &e;
    if (e.name == "face") face = &e;
  }
  if (vertex == nullptr)
    return InvalidArgumentError(fmt::format("{}:{}: PLY header: no 'element vertex' (a mesh needs vertices)", path,
                                            header_lines));
  VertexLayout layout;
  const char* const kPos[3] = {"x", "y", "z"};
  const char* const kNormal[3] = {"nx", "ny", "nz"};
  const char* const kColor[3] = {"red", "green", "blue"};
  for (int k = 0; k < 3; ++k) {
    layout.position[k] = FindProperty(*vertex, kPos[k]);
    layout.normal[k] = FindProperty(*vertex, kNormal[k]);
    layout.color[k] = FindProperty(*vertex, kColor[k]);
    if (layout.position[k] < 0)
      return InvalidArgumentError(fmt::format("{}:{}: PLY header: element vertex: missing scalar property '{}' "
                                              "(positions need x, y and z)", path, vertex->header_line, kPos[k]));
  }
  const bool has_normals = layout.normal[0] >= 0 && layout.normal[1] >= 0 && layout.normal[2] >= 0;
  const bool has_colors = layout.color[0] >= 0 && layout.color[1] >= 0 && layout.color[2] >= 0;
  int face_list = -1;
  if (face != nullptr) {
    for (size_t i = 0; i < face->properties.size(); ++i) {
      const Property& p = face->properties[i];
      if (p.is_list && (p.name == "vertex_indices" || p.name == "vertex_index")) face_list = static_cast<int>(i);
    }
    if (face_list < 0)
      return InvalidArgumentError(fmt::format("{}:{}: PLY header: element face: no 'property list <count> <int> "
                                              "vertex_indices' (or vertex_index)", path, face->header_line));
    if (IsFloat(face->properties[face_list].type))
      return InvalidArgumentError(fmt::format("{}:{}: PLY header: element face: vertex_indices items must be an "
                                              "integer type, not float", path, face->header_line));
  }

  TriangleMesh mesh;
  mesh.vertices.reserve(vertex->count);
  if (has_normals) mesh.normals.reserve(vertex->count);
  if (has_colors) mesh.colors.reserve(vertex->count);
  if (face != nullptr) mesh.triangles.reserve(face->count);
  int64_t faces_read = 0;

  BodyReader reader(path, std::string_view(bytes).substr(body_offset), header.format, header_lines);
  auto truncated = [&]() {
    return DataLossError(fmt::format(
        "{}: truncated PLY body: expected {} vertices and {} faces, read {} vertices and {} faces{}", path,
        vertex->count, face ? face->count : 0, mesh.vertices.size(), faces_read,
        reader.ascii() ? fmt::format(" (ended at line {})", reader.line()) : std::string()));
  };
  auto bad_value = [&](const Element& e, int64_t index, const Property& p) {
    return InvalidArgumentError(fmt::format("{}:{}: {} {}: property '{}': not a number", path, reader.line(), e.name,
                                            index, p.name));
  };
  std::vector<double> values;
  for (const Element& e : header.elements) {
    for (int64_t i = 0; i < e.count; ++i) {
      if (!reader.BeginInstance()) return truncated();
      values.assign(e.properties.size(), 0.0);
      for (size_t pi = 0; pi < e.properties.size(); ++pi) {
        const Property& p = e.properties[pi];
        bool bad = false;
        if (!p.is_list) {
          std::optional<double> v = reader.Next(p.type, &bad);
          if (bad) return bad_value(e, i, p);
          if (!v) return truncated();
          values[pi] = *v;
          continue;
        }
        std::optional<double> n = reader.Next(p.count_type, &bad);
        if (bad) return bad_value(e, i, p);
        if (!n) return truncated();
        if (*n < 0 || *n != std::floor(*n))
          return InvalidArgumentError(fmt::format("{}:{}: {} {}: property '{}': list count {} is not a "
                                                  "non-negative integer", path, reader.line(), e.name, i, p.name, *n));
        const int64_t count = static_cast<int64_t>(*n);
        const bool is_indices = &e == face && static_cast<int>(pi) == face_list;
        if (is_indices && count < 3)
          return InvalidArgumentError(fmt::format("{}:{}: face {}: {} vertex indices; a face needs at least 3",
                                                  path, reader.line(), i, count));
        int first = 0, prev = 0;
        for (int64_t k = 0; k < count; ++k) {
          std::optional<double> v = reader.Next(p.type, &bad);
          if (bad) return bad_value(e, i, p);
          if (!v) return truncated();
          if (!is_indices) continue;
          if (*v < 0 || *v >= static_cast<double>(vertex->count) || *v != std::floor(*v))
            return InvalidArgumentError(fmt::format("{}:{}: face {}: vertex index {} is out of range [0, {})", path,
                                                    reader.line(), i, *v, vertex->count));
          const int idx = static_cast<int>(*v);
          if (k == 0) first = idx;
          else if (k >= 2) mesh.triangles.emplace_back(first, prev, idx);  // polygon → triangle fan
          prev = idx;
        }
      }
      if (reader.LineHasLeftovers())
        return InvalidArgumentError(fmt::format("{}:{}: {} {}: more values on the line than the header's {} "
                                                "properties", path, reader.line(), e.name, i, e.properties.size()));
      if (&e == vertex) {
        mesh.vertices.emplace_back(static_cast<float>(values[layout.position[0]]),
                                   static_cast<float>(values[layout.position[1]]),
                                   static_cast<float>(values[layout.position[2]]));
        if (has_normals)
          mesh.normals.emplace_back(static_cast<float>(values[layout.normal[0]]),
                                    static_cast<float>(values[layout.normal[1]]),
                                    static_cast<float>(values[layout.normal[2]]));
        if (has_colors)
          mesh.colors.push_back(Rgb8{ToColorByte(values[layout.color[0]], e.properties[layout.color[0]].type),
                                     ToColorByte(values[layout.color[1]], e.properties[layout.color[1]].type),
                                     ToColorByte(values[layout.color[2]], e.properties[layout.color[2]].type)});
      } else if (&e == face) {
        ++faces_read;
      }
    }
  }
  return mesh;
}

namespace {

template <class T>
void Append(std::string* out, const T& v) {
  static_assert(std::endian::native == std::endian::little, "the PLY writer assumes a little-endian host");
  out->append(reinterpret_cast<const char*>(&v), sizeof(T));
}

}  // namespace

Status WritePly(const TriangleMesh& mesh, const std::string& path) {
  const size_t nv = mesh.vertices.size();
  if (!mesh.normals.empty() && mesh.normals.size() != nv)
    return InvalidArgumentError(fmt::format("{}: mesh has {} normals for {} vertices (need none or one per vertex)",
                                            path, mesh.normals.size(), nv));
  if (!mesh.colors.empty() && mesh.colors.size() != nv)
    return InvalidArgumentError(fmt::format("{}: mesh has {} colours for {} vertices (need none or one per vertex)",
                                            path, mesh.colors.size(), nv));
  for (size_t f = 0; f < mesh.triangles.size(); ++f)
    for (int k = 0; k < 3; ++k)
      if (mesh.triangles[f][k] < 0 || static_cast<size_t>(mesh.triangles[f][k]) >= nv)
        return InvalidArgumentError(fmt::format("{}: triangle {} has vertex index {} out of range [0, {})", path, f,
                                                mesh.triangles[f][k], nv));
  const bool normals = !mesh.normals.empty();
  const bool colors = !mesh.colors.empty();

  std::string out = fmt::format("ply\nformat binary_little_endian 1.0\ncomment holocap\nelement vertex {}\n"
                                "property float x\nproperty float y\nproperty float z\n", nv);
  if (normals) out += "property float nx\nproperty float ny\nproperty float nz\n";
  if (colors) out += "property uchar red\nproperty uchar green\nproperty uchar blue\n";
  out += fmt::format("element face {}\nproperty list uchar int vertex_indices\nend_header\n", mesh.triangles.size());
  out.reserve(out.size() + nv * (12 + (normals ? 12 : 0) + (colors ? 3 : 0)) + mesh.triangles.size() * 13);
  for (size_t i = 0; i < nv; ++i) {
    for (int k = 0; k < 3; ++k) Append(&out, mesh.vertices[i][k]);
    if (normals)
      for (int k = 0; k < 3; ++k) Append(&out, mesh.normals[i][k]);
    if (colors) {
      Append(&out, mesh.colors[i].r);
      Append(&out, mesh.colors[i].g);
      Append(&out, mesh.colors[i].b);
    }
  }
  for (const Eigen::Vector3i& t : mesh.triangles) {
    Append(&out, static_cast<uint8_t>(3));
    for (int k = 0; k < 3; ++k) Append(&out, static_cast<int32_t>(t[k]));
  }

  return WriteFileAtomically(path, out);
}

}  // namespace holocap
