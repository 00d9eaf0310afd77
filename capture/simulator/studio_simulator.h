// The studio simulator: renders what every sensor bar of a rig sees of an animated subject, with
// the sensor model applied, foreground masks and exact ground truth.
//
// Per frame f (rig time f / fps) and sensor s: the subject's mesh at the sensor's capture time
// (rig time plus optional Gaussian jitter) plus, optionally, a checkered floor (5 m square at
// y = 0) is z-buffered into the depth camera (RasterBuffer), turned into counts by the sensor
// model (sensor_model.h), masked (non-zero where the nearest surface is the subject), and
// rendered into the colour camera with the subject's texture and simple shading (ambient plus
// one directional light from above), then colour noise. Background pixels without any surface
// are dark grey. A sensor's frame is dropped (absent from the FrameSet) with probability
// `drop_rate`. Sensors are rendered in parallel on `threads` std::threads; results do not depend
// on the thread count.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(auto subject, MakeSubject("cesiumman", source_dir));
//   HOLOCAP_ASSIGN_OR_RETURN(auto sim, StudioSimulator::Create(MakeStudio8Rig(), std::move(subject), {}));
//   HOLOCAP_ASSIGN_OR_RETURN(SimulatedFrame frame, sim->Render(0));
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "calib/rig.h"
#include "capture/frame.h"
#include "capture/simulator/rasterizer.h"
#include "capture/simulator/sensor_model.h"
#include "capture/simulator/subject.h"
#include "core/mesh.h"
#include "core/status.h"

namespace holocap::capture {

struct StudioSimulatorOptions {
  double fps = 30.0;
  uint64_t seed = 1;
  SensorModelOptions sensor;     // sensor.enabled = false: ideal sensors
  double drop_rate = 0.0;        // probability that a sensor drops a frame, [0, 1)
  double jitter_ns = 0.0;        // σ of each sensor's capture-time jitter, ns (0 = in sync)
  bool render_floor = true;      // the floor also appears in depth and colour (outside the mask)
  bool render_color = true;
  int threads = 0;               // 0: std::thread::hardware_concurrency()

  // kInvalidArgument naming the field.
  Status Validate() const;
};

struct SimulatedFrame {
  FrameSet frame_set;        // present sensors only; stamps are capture time − time_offset_ns
  TriangleMesh ground_truth;  // the subject at rig time, world frame, metres
  double time_s = 0;          // rig time
};

class StudioSimulator {
 public:
  // kInvalidArgument for an invalid rig or options.
  static Result<std::unique_ptr<StudioSimulator>> Create(calib::Rig rig, std::unique_ptr<Subject> subject,
                                                         const StudioSimulatorOptions& options);

  // Renders frame `frame` (>= 0). Deterministic for a given seed.
  Result<SimulatedFrame> Render(int64_t frame);
  // The same into `out`, reusing its image buffers when the sizes match (no page faults for a
  // caller that renders frame after frame).
  Status RenderInto(int64_t frame, SimulatedFrame* out);

  const calib::Rig& rig() const { return rig_; }
  const Subject& subject() const { return *subject_; }
  const StudioSimulatorOptions& options() const { return options_; }
  // Rig time of a frame, ns.
  int64_t RigTimeNs(int64_t frame) const;

 private:
  struct Scene {
    std::vector<Eigen::Vector3f> vertices;  // world
    std::vector<Eigen::Vector3f> normals;   // world, per vertex
    std::vector<Eigen::Vector3i> triangles;
    size_t subject_triangles = 0;
    size_t subject_vertices = 0;
  };
  struct Scratch {
    RasterBuffer pinhole, distorted;
    std::vector<Eigen::Vector3f> cam_vertices, triangle_normals;
    Scene scene;  // used when the sensor has its own capture time
  };

  StudioSimulator(calib::Rig rig, std::unique_ptr<Subject> subject, const StudioSimulatorOptions& options);
  void BuildScene(double t_s, Scene* scene) const;
  void RenderSensor(int sensor, int64_t frame, const Scene& scene, Scratch* scratch, Frame* out) const;
  // `cam_vertices`: the scene in the colour camera's frame, `k` its pinhole part (for each
  // pixel's texture footprint).
  void ShadeColor(const RasterBuffer& buffer, const Scene& scene, std::span<const Eigen::Vector3f> cam_vertices,
                  const PinholeIntrinsics& k, ColorImage* out) const;

  calib::Rig rig_;
  std::unique_ptr<Subject> subject_;
  StudioSimulatorOptions options_;
  int threads_ = 1;
  std::vector<DistortionLookup> depth_lookup_, color_lookup_;  // per sensor; empty = no distortion
  // Floor: static geometry appended after the subject.
  std::vector<Eigen::Vector3f> floor_vertices_;
  std::vector<Eigen::Vector3i> floor_triangles_;
  std::vector<Rgb8> floor_colors_;   // per floor vertex
  std::vector<Rgb8> floor_shaded_;   // per floor triangle, shaded
  std::vector<Scratch> scratch_;
};

}  // namespace holocap::capture
