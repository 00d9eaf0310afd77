#include "capture/simulator/studio_simulator.h"

#include <fmt/format.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <random>
#include <thread>

namespace holocap::capture {
namespace {

constexpr Rgb8 kBackground{40, 40, 44};
// Unit direction towards the light (from above, front-right).
const Eigen::Vector3f kLight = Eigen::Vector3f(0.3f, 1.0f, 0.4f).normalized();
constexpr uint64_t kTimingStream = 0x7469'6d69'6e67ull;  // "timing": drops and jitter

// Runs fn(i) for i in [0, n) on `threads` threads.
template <class Fn>
void ParallelFor(int n, int threads, Fn&& fn) {
  if (threads <= 1 || n <= 1) {
    for (int i = 0; i < n; ++i) fn(i, 0);
    return;
  }
  std::atomic<int> next{0};
  std::vector<std::thread> pool;
  const int t = std::min(threads, n);
  for (int w = 0; w < t; ++w)
    pool.emplace_back([&, w] {
      for (int i = next++; i < n; i = next++) fn(i, w);
    });
  for (auto& th : pool) th.join();
}

}  // namespace

Status StudioSimulatorOptions::Validate() const {
  if (!(fps > 0 && fps <= 1000)) return InvalidArgumentError(fmt::format("fps = {} must be in (0, 1000]", fps));
  if (!(drop_rate >= 0 && drop_rate < 1)) return InvalidArgumentError(fmt::format("drop rate = {} must be in [0, 1)", drop_rate));
  if (!(jitter_ns >= 0 && jitter_ns < 1e9)) return InvalidArgumentError(fmt::format("jitter = {} ns must be in [0, 1e9)", jitter_ns));
  if (threads < 0) return InvalidArgumentError(fmt::format("threads = {} must be >= 0", threads));
  return sensor.Validate();
}

StudioSimulator::StudioSimulator(calib::Rig rig, std::unique_ptr<Subject> subject, const StudioSimulatorOptions& options)
    : rig_(std::move(rig)), subject_(std::move(subject)), options_(options) {}

Result<std::unique_ptr<StudioSimulator>> StudioSimulator::Create(calib::Rig rig, std::unique_ptr<Subject> subject,
                                                                 const StudioSimulatorOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  HOLOCAP_RETURN_IF_ERROR(rig.Validate());
  if (rig.sensors.empty()) return InvalidArgumentError("the rig has no sensors");
  if (!subject) return InvalidArgumentError("no subject");
  auto sim = std::unique_ptr<StudioSimulator>(new StudioSimulator(std::move(rig), std::move(subject), options));
  const int n = static_cast<int>(sim->rig_.sensors.size());
  const int hw = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  sim->threads_ = std::min(n, options.threads > 0 ? options.threads : hw);
  sim->depth_lookup_.resize(n);
  sim->color_lookup_.resize(n);
  for (int s = 0; s < n; ++s) {
    const calib::Sensor& sensor = sim->rig_.sensors[s];
    if (!sensor.depth.distortion.IsNone()) sim->depth_lookup_[s] = BuildDistortionLookup(sensor.depth);
    if (!sensor.color.distortion.IsNone()) sim->color_lookup_[s] = BuildDistortionLookup(sensor.color);
  }
  if (options.render_floor) {
    // 20 x 20 tiles of 0.25 m: small tiles, so the near-plane rule (RasterOptions::near_m) only
    // removes tiles outside every field of view.
    constexpr int kTiles = 20;
    constexpr float kTile = 0.25f, kHalf = kTiles * kTile / 2;
    for (int i = 0; i < kTiles; ++i)
      for (int j = 0; j < kTiles; ++j) {
        const int base = static_cast<int>(sim->floor_vertices_.size());
        const float x0 = -kHalf + i * kTile, z0 = -kHalf + j * kTile;
        sim->floor_vertices_.insert(sim->floor_vertices_.end(),
                                    {{x0, 0, z0}, {x0 + kTile, 0, z0}, {x0 + kTile, 0, z0 + kTile}, {x0, 0, z0 + kTile}});
        const Rgb8 c = (i + j) % 2 ? Rgb8{150, 150, 150} : Rgb8{95, 95, 100};
        sim->floor_colors_.insert(sim->floor_colors_.end(), 4, c);
        // Counter-clockwise seen from above (+y).
        sim->floor_triangles_.emplace_back(base, base + 2, base + 1);
        sim->floor_triangles_.emplace_back(base, base + 3, base + 2);
      }
    // The floor's normal is +y: each tile is flat-shaded with the same light as the subject.
    const float shade = 0.4f + 0.6f * kLight.y();
    for (size_t t = 0; t < sim->floor_triangles_.size(); ++t) {
      const Rgb8 c = sim->floor_colors_[sim->floor_triangles_[t][0]];
      auto s = [&](uint8_t v) { return static_cast<uint8_t>(std::min(255.0f, shade * v + 0.5f)); };
      sim->floor_shaded_.push_back({s(c.r), s(c.g), s(c.b)});
    }
  }
  sim->scratch_.resize(sim->threads_);
  return sim;
}

int64_t StudioSimulator::RigTimeNs(int64_t frame) const {
  return static_cast<int64_t>(std::llround(static_cast<double>(frame) * 1e9 / options_.fps));
}

void StudioSimulator::BuildScene(double t_s, Scene* scene) const {
  subject_->PositionsAt(t_s, &scene->vertices);
  scene->subject_vertices = scene->vertices.size();
  scene->subject_triangles = subject_->triangles().size();
  scene->triangles = subject_->triangles();
  const int offset = static_cast<int>(scene->subject_vertices);
  scene->vertices.insert(scene->vertices.end(), floor_vertices_.begin(), floor_vertices_.end());
  for (const Eigen::Vector3i& t : floor_triangles_) scene->triangles.push_back(t + Eigen::Vector3i::Constant(offset));
  ComputeVertexNormals(scene->vertices, scene->triangles, &scene->normals);
}

namespace {

// Texture coordinates as a function of the ray r = (x, y, 1) through a triangle's plane (camera
// frame): projective, uv(r) = U r / (n · r). A point of the plane is P = (d0 / (n · r)) r with
// d0 = n · p0, and its barycentrics are b_k = g_k · (P − p0) with the dual vectors g_k of the
// edges, so b_k (n · r) = (d0 g_k − (g_k · p0) n) · r is linear in r. Per pixel the footprint is
// then ∂uv/∂x = (U.col(0) − uv n.x) / (n · r) (and y), in normalised image units.
struct TextureMap {
  Eigen::Matrix<float, 2, 3> u;
  Eigen::Vector3f n;
  bool ok = false;
};

TextureMap MakeTextureMap(const Eigen::Vector3f& p0f, const Eigen::Vector3f& p1f, const Eigen::Vector3f& p2f,
                          const Eigen::Vector2f& uv0, const Eigen::Vector2f& uv1, const Eigen::Vector2f& uv2) {
  TextureMap m;
  const Eigen::Vector3d p0 = p0f.cast<double>(), e1 = (p1f - p0f).cast<double>(), e2 = (p2f - p0f).cast<double>();
  const Eigen::Vector3d n = e1.cross(e2);
  const double den = n.squaredNorm();
  if (!(den > 1e-30)) return m;
  const Eigen::Vector3d g1 = e2.cross(n) / den, g2 = n.cross(e1) / den;  // g_i · e_j = δ_ij, g_i · n = 0
  const double d0 = n.dot(p0);
  const Eigen::Vector3d a1 = d0 * g1 - g1.dot(p0) * n, a2 = d0 * g2 - g2.dot(p0) * n;
  const Eigen::Vector2d q0 = uv0.cast<double>(), d1 = (uv1 - uv0).cast<double>(), d2 = (uv2 - uv0).cast<double>();
  m.u = (q0 * n.transpose() + d1 * a1.transpose() + d2 * a2.transpose()).cast<float>();
  m.n = n.cast<float>();
  m.ok = true;
  return m;
}

}  // namespace

void StudioSimulator::ShadeColor(const RasterBuffer& buf, const Scene& scene,
                                 std::span<const Eigen::Vector3f> cam_vertices, const PinholeIntrinsics& k,
                                 ColorImage* out) const {
  if (out->width() != buf.width || out->height() != buf.height) *out = ColorImage(buf.width, buf.height);
  const Eigen::Vector3f light = kLight;
  const auto& colors = subject_->vertex_colors();
  const auto& uvs = subject_->uvs();
  const auto& textured = subject_->triangle_textured();
  // Per textured triangle, its texture map in this camera (pixel footprints below).
  std::vector<TextureMap> maps(scene.subject_triangles);
  for (size_t t = 0; t < scene.subject_triangles; ++t)
    if (textured[t]) {
      const Eigen::Vector3i& tri = scene.triangles[t];
      maps[t] = MakeTextureMap(cam_vertices[tri[0]], cam_vertices[tri[1]], cam_vertices[tri[2]], uvs[tri[0]],
                               uvs[tri[1]], uvs[tri[2]]);
    }
  // One pixel is 1/fx (1/fy) in normalised image units; texture coordinates × size are texels.
  const Eigen::Vector2f tex_size(static_cast<float>(subject_->texture().width()),
                                 static_cast<float>(subject_->texture().height()));
  const Eigen::Vector2f texel_scale_x = tex_size / static_cast<float>(k.fx);
  const Eigen::Vector2f texel_scale_y = tex_size / static_cast<float>(k.fy);
  Rgb8* px = out->data();
  for (size_t i = 0; i < buf.triangle.size(); ++i) {
    const int32_t t = buf.triangle[i];
    if (t < 0) { px[i] = kBackground; continue; }
    if (static_cast<size_t>(t) >= scene.subject_triangles) {  // floor: flat tiles
      px[i] = floor_shaded_[t - scene.subject_triangles];
      continue;
    }
    const Eigen::Vector3i& tri = scene.triangles[t];
    const float b1 = buf.b1[i], b2 = buf.b2[i], b0 = 1 - b1 - b2;
    Eigen::Vector3f n = b0 * scene.normals[tri[0]] + b1 * scene.normals[tri[1]] + b2 * scene.normals[tri[2]];
    n.normalize();
    const float shade = 0.4f + 0.6f * std::max(0.0f, n.dot(light));
    Eigen::Vector3f c;
    if (textured[t]) {
      const Eigen::Vector2f uv = b0 * uvs[tri[0]] + b1 * uvs[tri[1]] + b2 * uvs[tri[2]];
      // The pixel's footprint on the texture: how far its texture coordinates move one pixel
      // right and one down (pinhole pixels, on the triangle's plane), in texels.
      Eigen::Vector2f dx = Eigen::Vector2f::Zero(), dy = Eigen::Vector2f::Zero();
      const TextureMap& m = maps[t];
      if (m.ok) {
        const Eigen::Vector3f hit = b0 * cam_vertices[tri[0]] + b1 * cam_vertices[tri[1]] + b2 * cam_vertices[tri[2]];
        const Eigen::Vector3f r = hit.z() > 0 ? Eigen::Vector3f(hit.x() / hit.z(), hit.y() / hit.z(), 1.0f)
                                              : Eigen::Vector3f::Zero();
        const float nr = m.n.dot(r);
        if (std::abs(nr) > 0) {
          dx = (m.u.col(0) - uv * m.n.x()).cwiseProduct(texel_scale_x) / nr;
          dy = (m.u.col(1) - uv * m.n.y()).cwiseProduct(texel_scale_y) / nr;
        }
      }
      c = subject_->SampleTexture(uv, dx, dy);
    } else {
      auto col = [&](int v) {
        const Rgb8& r = colors[v];
        return Eigen::Vector3f(r.r, r.g, r.b);
      };
      c = b0 * col(tri[0]) + b1 * col(tri[1]) + b2 * col(tri[2]);
    }
    c = (shade * c).cwiseMin(255.0f).cwiseMax(0.0f);
    px[i] = {static_cast<uint8_t>(c.x() + 0.5f), static_cast<uint8_t>(c.y() + 0.5f), static_cast<uint8_t>(c.z() + 0.5f)};
  }
}

void StudioSimulator::RenderSensor(int s, int64_t frame, const Scene& scene, Scratch* scratch, Frame* out) const {
  const calib::Sensor& sensor = rig_.sensors[s];
  std::mt19937_64 rng(SensorStreamSeed(options_.seed, frame, s));
  const RasterOptions raster;

  // Depth camera.
  const PinholeIntrinsics dk = PinholeIntrinsics::Of(sensor.depth);
  TransformVertices(scene.vertices, sensor.world_T_depth.inverse(), &scratch->cam_vertices);
  scratch->pinhole.Reset(dk.width, dk.height);
  Rasterize(scratch->cam_vertices, scene.triangles, dk, raster, &scratch->pinhole);
  const RasterBuffer* depth_buf = &scratch->pinhole;
  if (!depth_lookup_[s].empty()) {
    RemapToDistorted(scratch->pinhole, depth_lookup_[s], scratch->cam_vertices, scene.triangles, &scratch->distorted);
    depth_buf = &scratch->distorted;
  }
  auto& tn = scratch->triangle_normals;
  tn.resize(scene.triangles.size());
  for (size_t t = 0; t < scene.triangles.size(); ++t) {
    const Eigen::Vector3i& tri = scene.triangles[t];
    const auto& v = scratch->cam_vertices;
    tn[t] = (v[tri[1]] - v[tri[0]]).cross(v[tri[2]] - v[tri[0]]).normalized();
  }
  const DepthSensorSpec spec{sensor.depth_unit_m, sensor.min_depth_m, sensor.max_depth_m};
  SimulateDepth(*depth_buf, tn, dk, spec, options_.sensor, &rng, &out->depth);
  if (out->mask.width() != dk.width || out->mask.height() != dk.height) out->mask = Mask(dk.width, dk.height);
  const int32_t nst = static_cast<int32_t>(scene.subject_triangles);
  for (size_t i = 0; i < depth_buf->triangle.size(); ++i) {
    const int32_t t = depth_buf->triangle[i];
    out->mask.data()[i] = t >= 0 && t < nst ? 255 : 0;
  }

  // Colour camera.
  if (options_.render_color) {
    const PinholeIntrinsics ck = PinholeIntrinsics::Of(sensor.color);
    TransformVertices(scene.vertices, sensor.world_T_color().inverse(), &scratch->cam_vertices);
    scratch->pinhole.Reset(ck.width, ck.height);
    Rasterize(scratch->cam_vertices, scene.triangles, ck, raster, &scratch->pinhole);
    const RasterBuffer* color_buf = &scratch->pinhole;
    if (!color_lookup_[s].empty()) {
      RemapToDistorted(scratch->pinhole, color_lookup_[s], scratch->cam_vertices, scene.triangles, &scratch->distorted);
      color_buf = &scratch->distorted;
    }
    ShadeColor(*color_buf, scene, scratch->cam_vertices, ck, &out->color);
    AddColorNoise(options_.sensor, &rng, &out->color);
  } else {
    out->color = ColorImage();
  }
}

Result<SimulatedFrame> StudioSimulator::Render(int64_t frame) {
  SimulatedFrame result;
  HOLOCAP_RETURN_IF_ERROR(RenderInto(frame, &result));
  return result;
}

Status StudioSimulator::RenderInto(int64_t frame, SimulatedFrame* out) {
  if (frame < 0) return InvalidArgumentError(fmt::format("frame {} must be >= 0", frame));
  const int n = static_cast<int>(rig_.sensors.size());
  SimulatedFrame& result = *out;
  const int64_t rig_ns = RigTimeNs(frame);
  result.time_s = rig_ns * 1e-9;
  result.frame_set.index = frame;
  result.frame_set.rig_time_ns = rig_ns;

  // Timing: which sensors capture, and when (a stream separate from the noise).
  std::vector<int> present;
  std::vector<int64_t> capture_ns;
  for (int s = 0; s < n; ++s) {
    std::mt19937_64 timing(SensorStreamSeed(options_.seed ^ kTimingStream, frame, s));
    const uint64_t r = timing();
    const double u_drop = (r >> 11) * (1.0 / 9007199254740992.0);
    const double g = GaussianFromBits(static_cast<uint32_t>(timing()));
    if (u_drop < options_.drop_rate) continue;
    present.push_back(s);
    capture_ns.push_back(rig_ns + static_cast<int64_t>(std::llround(options_.jitter_ns * g)));
  }

  Scene shared;
  const bool jitter = options_.jitter_ns > 0;
  if (!jitter) BuildScene(result.time_s, &shared);
  result.frame_set.frames.resize(present.size());
  ParallelFor(static_cast<int>(present.size()), threads_, [&](int i, int worker) {
    Scratch* scratch = &scratch_[worker];
    const Scene* scene = &shared;
    if (jitter) {
      BuildScene(capture_ns[i] * 1e-9, &scratch->scene);
      scene = &scratch->scene;
    }
    Frame& f = result.frame_set.frames[i];
    f.sensor_index = present[i];
    f.stamp_ns = capture_ns[i] - rig_.sensors[present[i]].time_offset_ns;
    RenderSensor(present[i], frame, *scene, scratch, &f);
  });
  result.ground_truth = subject_->MeshAt(result.time_s);
  return OkStatus();
}

}  // namespace holocap::capture
