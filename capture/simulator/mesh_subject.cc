#include "capture/simulator/mesh_subject.h"

#include <Eigen/Geometry>
#include <fmt/format.h>

#include <cmath>
#include <fstream>
#include <sstream>

#include "core/ply_io.h"

namespace holocap::capture {
namespace {

constexpr double kPi = 3.14159265358979323846;

struct MotionName {
  ProceduralMotion motion;
  const char* name;
};
constexpr MotionName kMotions[] = {{ProceduralMotion::kBend, "bend"},     {ProceduralMotion::kTwist, "twist"},
                                   {ProceduralMotion::kBulge, "bulge"},   {ProceduralMotion::kFast, "fast"},
                                   {ProceduralMotion::kContact, "contact"}, {ProceduralMotion::kSpin, "spin"},
                                   {ProceduralMotion::kRigid, "rigid"}};

// Places `v` with its largest bounding-box side `size_m`, min y = 0, centred at x = z = 0.
void PlaceOnStage(std::vector<Eigen::Vector3f>* v, float size_m, float* height, float* half_width) {
  Eigen::Vector3f lo = Eigen::Vector3f::Constant(std::numeric_limits<float>::max()), hi = -lo;
  for (const auto& p : *v) { lo = lo.cwiseMin(p); hi = hi.cwiseMax(p); }
  const float s = size_m / (hi - lo).maxCoeff();
  const Eigen::Vector3f c(0.5f * (lo.x() + hi.x()), lo.y(), 0.5f * (lo.z() + hi.z()));
  for (auto& p : *v) p = s * (p - c);
  *height = s * (hi.y() - lo.y());
  *half_width = 0.5f * s * (hi.x() - lo.x());
}

float SmoothStep(float a, float b, float x) {
  const float t = std::clamp((x - a) / (b - a), 0.0f, 1.0f);
  return t * t * (3 - 2 * t);
}

}  // namespace

Result<ProceduralMotion> ParseProceduralMotion(const std::string& name) {
  for (const MotionName& m : kMotions)
    if (name == m.name) return m.motion;
  return InvalidArgumentError(fmt::format("unknown motion '{}'; use one of bend, twist, bulge, fast, contact, spin, rigid", name));
}

const char* ProceduralMotionName(ProceduralMotion motion) {
  for (const MotionName& m : kMotions)
    if (motion == m.motion) return m.name;
  return "?";
}

Result<TriangleMesh> ReadObj(const std::string& path) {
  std::ifstream in(path);
  if (!in) return NotFoundError(fmt::format("{}: cannot open OBJ file; check the path", path));
  TriangleMesh mesh;
  std::string line;
  int line_no = 0;
  std::vector<std::pair<int, std::vector<long>>> faces;  // line, raw indices
  while (std::getline(in, line)) {
    ++line_no;
    std::istringstream ss(line);
    std::string tag;
    if (!(ss >> tag) || tag[0] == '#') continue;
    if (tag == "v") {
      float x, y, z;
      if (!(ss >> x >> y >> z) || !std::isfinite(x) || !std::isfinite(y) || !std::isfinite(z))
        return InvalidArgumentError(fmt::format("{}:{}: 'v' needs three finite numbers: '{}'", path, line_no, line));
      mesh.vertices.emplace_back(x, y, z);
    } else if (tag == "f") {
      std::vector<long> idx;
      std::string tok;
      while (ss >> tok) {
        // "v", "v/vt", "v//vn" or "v/vt/vn": the vertex index is the first field.
        char* end = nullptr;
        const long v = std::strtol(tok.c_str(), &end, 10);
        if (end == tok.c_str() || v == 0 || (*end != '\0' && *end != '/'))
          return InvalidArgumentError(fmt::format("{}:{}: bad face index '{}'", path, line_no, tok));
        idx.push_back(v);
      }
      if (idx.size() < 3) return InvalidArgumentError(fmt::format("{}:{}: a face needs at least 3 vertices", path, line_no));
      faces.emplace_back(line_no, std::move(idx));
    }
  }
  if (in.bad()) return DataLossError(fmt::format("{}: read error", path));
  const long nv = static_cast<long>(mesh.vertices.size());
  for (const auto& [ln, idx] : faces) {
    std::vector<int> v;
    for (long i : idx) {
      const long r = i > 0 ? i - 1 : nv + i;  // negative: relative to the end
      if (r < 0 || r >= nv)
        return InvalidArgumentError(fmt::format("{}:{}: face index {} out of range ({} vertices)", path, ln, i, nv));
      v.push_back(static_cast<int>(r));
    }
    for (size_t k = 1; k + 1 < v.size(); ++k) mesh.triangles.emplace_back(v[0], v[k], v[k + 1]);
  }
  if (mesh.triangles.empty()) return InvalidArgumentError(fmt::format("{}: no faces ('f' records) found", path));
  return mesh;
}

Result<std::unique_ptr<MeshSubject>> MeshSubject::Load(const std::filesystem::path& path, ProceduralMotion motion) {
  std::string ext = path.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), ::tolower);
  if (!std::filesystem::exists(path)) return NotFoundError(fmt::format("{}: mesh file not found; check --subject mesh:PATH:MOTION", path.string()));
  TriangleMesh mesh;
  if (ext == ".obj") {
    HOLOCAP_ASSIGN_OR_RETURN(mesh, ReadObj(path.string()));
  } else if (ext == ".ply") {
    HOLOCAP_ASSIGN_OR_RETURN(mesh, ReadPly(path.string()));
  } else {
    return InvalidArgumentError(fmt::format("{}: unsupported mesh extension '{}'; use .ply or .obj", path.string(), ext));
  }
  return FromMesh(mesh, motion, path.stem().string());
}

Result<std::unique_ptr<MeshSubject>> MeshSubject::FromMesh(const TriangleMesh& mesh, ProceduralMotion motion,
                                                           const std::string& name) {
  auto s = std::unique_ptr<MeshSubject>(new MeshSubject());
  s->name_ = name + ":" + ProceduralMotionName(motion);
  HOLOCAP_RETURN_IF_ERROR(s->Init(mesh, motion).WithContext(name));
  return s;
}

Status MeshSubject::Init(const TriangleMesh& mesh, ProceduralMotion motion) {
  if (mesh.vertices.empty() || mesh.triangles.empty()) return InvalidArgumentError("the mesh has no triangles");
  for (const Eigen::Vector3i& t : mesh.triangles)
    for (int k = 0; k < 3; ++k)
      if (t[k] < 0 || static_cast<size_t>(t[k]) >= mesh.vertices.size())
        return InvalidArgumentError(fmt::format("triangle index {} out of range ({} vertices)", t[k], mesh.vertices.size()));
  for (const auto& p : mesh.vertices)
    if (!p.allFinite()) return InvalidArgumentError("a vertex position is not finite");
  motion_ = motion;
  rest_ = mesh.vertices;
  const bool contact = motion == ProceduralMotion::kContact;
  PlaceOnStage(&rest_, contact ? 0.9f : 1.75f, &height_, &half_width_);
  if (!(height_ > 0)) return InvalidArgumentError("the mesh is flat in y (zero height)");
  // Orientation first (FinishLoading would flip the mirrored copy the wrong way): make the single
  // copy counter-clockwise from outside.
  triangles_ = mesh.triangles;
  double volume = 0;
  for (const auto& t : triangles_)
    volume += rest_[t[0]].cast<double>().dot(rest_[t[1]].cast<double>().cross(rest_[t[2]].cast<double>()));
  if (volume < 0)
    for (auto& t : triangles_) std::swap(t[1], t[2]);
  part_size_ = rest_.size();
  num_vertices_ = contact ? 2 * rest_.size() : rest_.size();
  if (contact) {
    // The mirrored copy has the opposite winding.
    const int n = static_cast<int>(rest_.size());
    const size_t nt = triangles_.size();
    for (size_t f = 0; f < nt; ++f) {
      const Eigen::Vector3i t = triangles_[f];
      triangles_.emplace_back(t[0] + n, t[2] + n, t[1] + n);
    }
  }
  vertex_colors_.resize(num_vertices_);
  for (size_t i = 0; i < num_vertices_; ++i) {
    const Eigen::Vector3f& p = rest_[i % rest_.size()];
    auto band = [](float v) { return static_cast<uint8_t>(std::clamp(128.0f + 100.0f * std::sin(v), 0.0f, 255.0f)); };
    vertex_colors_[i] = {band(9 * p.x()), band(9 * p.y() + 2.1f), band(9 * p.z() + 4.2f)};
  }
  fit_to_stage_ = false;
  // The triangles are oriented already; FinishLoading's signed-volume check sees a positive volume.
  return FinishLoading();
}

double MeshSubject::duration_s() const {
  switch (motion_) {
    case ProceduralMotion::kBulge: return 1.0;
    case ProceduralMotion::kSpin: return 3.0;
    case ProceduralMotion::kRigid: return 4.0;
    default: return 2.0;
  }
}

void MeshSubject::RawPositionsAt(double t_s, std::vector<Eigen::Vector3f>* out) const {
  const float t = static_cast<float>(t_s);
  const float h = height_;
  out->resize(num_vertices_);
  switch (motion_) {
    case ProceduralMotion::kBend: {
      const float k = 0.8f * std::sin(2 * kPi * t / 2.0) / h;  // curvature, 1/m
      for (size_t i = 0; i < rest_.size(); ++i) {
        const Eigen::Vector3f& p = rest_[i];
        if (std::abs(k) < 1e-6f) { (*out)[i] = p; continue; }
        const float r = 1.0f / k, a = k * p.y();
        (*out)[i] = {r - (r - p.x()) * std::cos(a), (r - p.x()) * std::sin(a), p.z()};
      }
      break;
    }
    case ProceduralMotion::kTwist: {
      const float amp = 1.0f * std::sin(2 * kPi * t / 2.0);
      for (size_t i = 0; i < rest_.size(); ++i) {
        const Eigen::Vector3f& p = rest_[i];
        const float a = amp * p.y() / h, c = std::cos(a), s = std::sin(a);
        (*out)[i] = {c * p.x() + s * p.z(), p.y(), -s * p.x() + c * p.z()};
      }
      break;
    }
    case ProceduralMotion::kBulge: {
      const float sn = std::sin(kPi * t / 1.0), b = 0.25f * sn * sn;
      for (size_t i = 0; i < rest_.size(); ++i) {
        const Eigen::Vector3f& p = rest_[i];
        const float u = (p.y() - 0.5f * h) / (0.2f * h);
        const float s = 1 + b * std::exp(-u * u);
        (*out)[i] = {s * p.x(), p.y(), s * p.z()};
      }
      break;
    }
    case ProceduralMotion::kFast: {
      const float alpha = 0.6f * std::sin(2 * kPi * 1.5 * t);
      const Eigen::Vector3f pivot(0, 0.55f * h, 0);
      for (size_t i = 0; i < rest_.size(); ++i) {
        const Eigen::Vector3f& p = rest_[i];
        const float a = alpha * SmoothStep(0.5f * h, 0.6f * h, p.y());
        const float c = std::cos(a), s = std::sin(a);
        const Eigen::Vector3f d = p - pivot;
        (*out)[i] = pivot + Eigen::Vector3f(c * d.x() - s * d.y(), s * d.x() + c * d.y(), d.z());
      }
      break;
    }
    case ProceduralMotion::kContact: {
      // Gap between the copies' bounding boxes: 0.4 m at t = 0, -5 mm (touching) at t = 1 s.
      const float gap = 0.4f * 0.5f * (1 + std::cos(2 * kPi * t / 2.0)) - 0.005f * 0.5f * (1 - std::cos(2 * kPi * t / 2.0));
      const float shift = half_width_ + 0.5f * gap;
      const size_t n = rest_.size();
      for (size_t i = 0; i < n; ++i) {
        const Eigen::Vector3f& p = rest_[i];
        (*out)[i] = {p.x() - shift, p.y(), p.z()};
        (*out)[i + n] = {-p.x() + shift, p.y(), p.z()};  // mirrored in x
      }
      break;
    }
    case ProceduralMotion::kSpin: {
      const float a = 2 * kPi * t / 3.0, c = std::cos(a), s = std::sin(a);
      for (size_t i = 0; i < rest_.size(); ++i) {
        const Eigen::Vector3f& p = rest_[i];
        (*out)[i] = {c * p.x() + s * p.z(), p.y(), -s * p.x() + c * p.z()};
      }
      break;
    }
    case ProceduralMotion::kRigid: {
      const float a = 2 * kPi * t / 4.0, c = std::cos(a), s = std::sin(a);
      const float rock = 0.2f * std::sin(2 * a), cr = std::cos(rock), sr = std::sin(rock);
      const Eigen::Vector3f centre(0.3f * std::sin(a), 0, 0.3f * (std::cos(a) - 1));
      const Eigen::Vector3f pivot(0, 0, 0);
      for (size_t i = 0; i < rest_.size(); ++i) {
        const Eigen::Vector3f& p = rest_[i];
        // Rock about x through the floor point, then turn about y, then move.
        const Eigen::Vector3f q(p.x(), cr * p.y() - sr * p.z(), sr * p.y() + cr * p.z());
        (*out)[i] = Eigen::Vector3f(c * q.x() + s * q.z(), q.y(), -s * q.x() + c * q.z()) + centre + pivot;
      }
      break;
    }
  }
}

}  // namespace holocap::capture
