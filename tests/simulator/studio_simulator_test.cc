// The studio simulator end to end: depth that re-renders consistently against ground truth,
// masks, colour, timing (drops, jitter), determinism, the studio8 rig files and sequence output.
#include "capture/simulator/studio_simulator.h"

#include <gtest/gtest.h>

#include <cmath>

#include "calib/rig_io.h"
#include "capture/sequence.h"
#include "capture/simulator/rasterizer.h"
#include "capture/simulator/simulate_sequence.h"
#include "capture/simulator/studio8_rig.h"
#include "tests/simulator/textured_square.h"
#include "tests/support/test_env.h"

namespace holocap::capture {
namespace {

std::unique_ptr<StudioSimulator> MakeSim(StudioSimulatorOptions o, Studio8Size size = Studio8Size::kFull,
                                         const std::string& spec = "cesiumman") {
  auto subject = MakeSubject(spec, testing::SourceDir());
  EXPECT_TRUE(subject.ok()) << subject.status().ToString();
  if (!subject.ok()) return nullptr;
  auto sim = StudioSimulator::Create(MakeStudio8Rig(size), std::move(subject).value(), o);
  EXPECT_TRUE(sim.ok()) << sim.status().ToString();
  return sim.ok() ? std::move(sim).value() : nullptr;
}

// The headline property (issue 3, "Done when"): at least 95% of valid simulated depth pixels lie
// within 3 sigma(z) of the ground-truth surface seen from that sensor, for CesiumMan and all 8
// bars. The reference is an independent z-buffer render of the written GT mesh.
TEST(StudioSimulatorTest, NoisyDepthReRendersWithinThreeSigmaOfGroundTruth) {
  StudioSimulatorOptions o;
  o.render_floor = false;
  o.render_color = false;
  auto sim = MakeSim(o);
  ASSERT_NE(sim, nullptr);
  for (int64_t frame : {0, 17}) {
    ASSERT_OK_AND_ASSIGN(SimulatedFrame f, sim->Render(frame));
    ASSERT_EQ(f.frame_set.frames.size(), 8u);
    for (const Frame& fr : f.frame_set.frames) {
      const calib::Sensor& sensor = sim->rig().sensors[fr.sensor_index];
      const Image<float> truth = RenderDepth(f.ground_truth.vertices, f.ground_truth.triangles, sensor.depth, sensor.world_T_depth);
      int valid = 0, within = 0, truth_pixels = 0;
      for (int y = 0; y < truth.height(); ++y)
        for (int x = 0; x < truth.width(); ++x) {
          truth_pixels += truth.at(x, y) > 0;
          if (!fr.depth.Valid(x, y)) continue;
          ++valid;
          const double z = truth.at(x, y);
          if (z > 0 && std::abs(fr.depth.DepthM(x, y) - z) <= 3 * AxialNoiseSigmaM(z, o.sensor)) ++within;
        }
      ASSERT_GT(truth_pixels, 20000) << sensor.id << ": the subject should fill part of the view";
      EXPECT_GT(valid, 0.8 * truth_pixels) << sensor.id << ": too much missing data";
      EXPECT_GE(within, 0.95 * valid) << sensor.id << " frame " << frame << ": " << within << " of " << valid;
    }
  }
}

TEST(StudioSimulatorTest, MasksMarkExactlyTheVisibleSubject) {
  StudioSimulatorOptions o;  // floor on: the mask must exclude it
  o.render_color = false;
  auto sim = MakeSim(o, Studio8Size::kSmall);
  ASSERT_NE(sim, nullptr);
  ASSERT_OK_AND_ASSIGN(SimulatedFrame f, sim->Render(5));
  for (const Frame& fr : f.frame_set.frames) {
    const calib::Sensor& sensor = sim->rig().sensors[fr.sensor_index];
    const Image<float> subject = RenderDepth(f.ground_truth.vertices, f.ground_truth.triangles, sensor.depth, sensor.world_T_depth);
    int mask = 0, subject_px = 0, floor_valid = 0;
    for (int y = 0; y < subject.height(); ++y)
      for (int x = 0; x < subject.width(); ++x) {
        const bool m = fr.mask.at(x, y) != 0;
        mask += m;
        subject_px += subject.at(x, y) > 0;
        if (m) {
          ASSERT_GT(subject.at(x, y), 0) << sensor.id << " mask outside the subject at " << x << "," << y;
        }
        if (!m && fr.depth.Valid(x, y)) ++floor_valid;
      }
    // The floor can hide only a sliver of the feet.
    EXPECT_GE(mask, 0.98 * subject_px) << sensor.id;
    EXPECT_GT(floor_valid, 1000) << sensor.id << ": the floor should be measured outside the mask";
  }
}

TEST(StudioSimulatorTest, ColourShowsTheTexturedSubjectWhereItProjects) {
  StudioSimulatorOptions o;
  o.render_floor = false;
  o.sensor.color_noise_sigma = 0;  // the background is then exactly (40, 40, 44)
  auto sim = MakeSim(o, Studio8Size::kSmall);
  ASSERT_NE(sim, nullptr);
  ASSERT_OK_AND_ASSIGN(SimulatedFrame f, sim->Render(3));
  for (const Frame& fr : f.frame_set.frames) {
    const calib::Sensor& sensor = sim->rig().sensors[fr.sensor_index];
    ASSERT_EQ(fr.color.width(), sensor.color.width);
    ASSERT_EQ(fr.color.height(), sensor.color.height);
    // Every GT vertex projects into the colour image onto (within a pixel of) a rendered subject
    // pixel, not the background: colour and geometry agree through world_T_color.
    const Transform color_T_world = sensor.world_T_color().inverse();
    int inside = 0, on_subject = 0;
    for (const Eigen::Vector3f& v : f.ground_truth.vertices) {
      const Eigen::Vector3d p = color_T_world * v.cast<double>();
      const Eigen::Vector2d uv = sensor.color.Project(p);
      const int x = static_cast<int>(std::lround(uv.x())), y = static_cast<int>(std::lround(uv.y()));
      if (!fr.color.InBounds(x, y)) continue;
      ++inside;
      // Within a pixel of a subject pixel (thin parts and silhouettes can miss pixel centres).
      bool hit = false;
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx)
          if (fr.color.InBounds(x + dx, y + dy) && !(fr.color.at(x + dx, y + dy) == Rgb8{40, 40, 44})) hit = true;
      on_subject += hit;
    }
    ASSERT_GT(inside, 2500) << sensor.id;
    EXPECT_GT(on_subject, 0.995 * inside) << sensor.id;
  }
}

// A one-texel checkerboard far finer than the pixels (about 3 texels per pixel at 2.5 m): a
// camera integrates it to flat grey, where sampling the texture at pixel centres alone would give
// a random black-and-white pattern (moiré).
TEST(StudioSimulatorTest, MinifiedTextureIntegratesToItsMeanInsteadOfAliasing) {
  ColorImage checker(2048, 2048);
  for (int y = 0; y < 2048; ++y)
    for (int x = 0; x < 2048; ++x) checker.at(x, y) = (x + y) % 2 ? Rgb8{255, 255, 255} : Rgb8{0, 0, 0};
  StudioSimulatorOptions o;
  o.render_floor = false;
  o.sensor.color_noise_sigma = 0;
  ASSERT_OK_AND_ASSIGN(auto sim, StudioSimulator::Create(MakeStudio8Rig(Studio8Size::kFull),
                                                         TexturedSquareForTest(std::move(checker)), o));
  ASSERT_OK_AND_ASSIGN(SimulatedFrame f, sim->Render(0));
  int views = 0;
  for (const Frame& fr : f.frame_set.frames) {
    // The square's flat shading is one factor per side: compare each pixel with its neighbours.
    double sum = 0, sq = 0;
    int n = 0;
    for (int y = 1; y + 1 < fr.color.height(); ++y)
      for (int x = 1; x + 1 < fr.color.width(); ++x) {
        bool inner = true;
        for (int dy = -1; dy <= 1; ++dy)
          for (int dx = -1; dx <= 1; ++dx) inner &= !(fr.color.at(x + dx, y + dy) == Rgb8{40, 40, 44});
        if (!inner) continue;
        const double d = fr.color.at(x, y).g - fr.color.at(x + 1, y).g;
        sum += d;
        sq += d * d;
        ++n;
      }
    if (n < 2000) continue;
    ++views;
    const double rms = std::sqrt(sq / n);
    EXPECT_LT(rms, 4.0) << "sensor " << fr.sensor_index << ": neighbouring pixels differ by " << rms << " levels RMS";
  }
  EXPECT_GE(views, 4);
}

TEST(StudioSimulatorTest, SameSeedGivesIdenticalBytesWhateverTheThreadCount) {
  StudioSimulatorOptions o;
  o.seed = 123;
  o.threads = 1;
  auto a = MakeSim(o, Studio8Size::kSmall);
  o.threads = 2;
  auto b = MakeSim(o, Studio8Size::kSmall);
  o.seed = 124;
  auto c = MakeSim(o, Studio8Size::kSmall);
  ASSERT_TRUE(a && b && c);
  ASSERT_OK_AND_ASSIGN(SimulatedFrame fa, a->Render(9));
  ASSERT_OK_AND_ASSIGN(SimulatedFrame fb, b->Render(9));
  ASSERT_OK_AND_ASSIGN(SimulatedFrame fc, c->Render(9));
  ASSERT_EQ(fa.frame_set.frames.size(), fb.frame_set.frames.size());
  for (size_t i = 0; i < fa.frame_set.frames.size(); ++i) {
    EXPECT_EQ(fa.frame_set.frames[i].depth.counts.pixels(), fb.frame_set.frames[i].depth.counts.pixels());
    EXPECT_TRUE(fa.frame_set.frames[i].color.pixels() == fb.frame_set.frames[i].color.pixels());
    EXPECT_NE(fa.frame_set.frames[i].depth.counts.pixels(), fc.frame_set.frames[i].depth.counts.pixels());
  }
}

TEST(StudioSimulatorTest, DroppedFramesAndJitterFollowTheOptions) {
  StudioSimulatorOptions o;
  o.render_color = false;
  o.drop_rate = 0.3;
  o.jitter_ns = 2e6;  // 2 ms
  auto sim = MakeSim(o, Studio8Size::kSmall);
  ASSERT_NE(sim, nullptr);
  int present = 0, total = 0;
  double sum2 = 0;
  for (int64_t f = 0; f < 25; ++f) {
    ASSERT_OK_AND_ASSIGN(SimulatedFrame fr, sim->Render(f));
    EXPECT_EQ(fr.frame_set.rig_time_ns, sim->RigTimeNs(f));
    EXPECT_EQ(sim->RigTimeNs(f), static_cast<int64_t>(std::llround(f * 1e9 / 30)));
    total += 8;
    for (const Frame& x : fr.frame_set.frames) {
      ++present;
      const double dt = static_cast<double>(x.stamp_ns - fr.frame_set.rig_time_ns);
      sum2 += dt * dt;
      EXPECT_EQ(fr.frame_set.ForSensor(x.sensor_index), &x);
    }
  }
  // 200 Bernoulli(0.7) trials: 3 sigma is about 0.1.
  EXPECT_NEAR(present / double(total), 0.7, 0.1);
  EXPECT_NEAR(std::sqrt(sum2 / present), 2e6, 0.3e6);
}

TEST(StudioSimulatorTest, Studio8YamlFilesAgreeWithTheBuiltInRig) {
  for (auto [file, size] : {std::pair{"configs/rig/studio8.yaml", Studio8Size::kFull},
                            std::pair{"configs/rig/studio8-small.yaml", Studio8Size::kSmall}}) {
    ASSERT_OK_AND_ASSIGN(calib::Rig loaded, calib::LoadRig((testing::SourceDir() / file).string()));
    const calib::Rig code = MakeStudio8Rig(size);
    ASSERT_EQ(loaded.sensors.size(), code.sensors.size()) << file;
    for (size_t i = 0; i < code.sensors.size(); ++i) {
      const calib::Sensor &a = loaded.sensors[i], &b = code.sensors[i];
      EXPECT_EQ(a.id, b.id);
      EXPECT_EQ(a.depth.width, b.depth.width);
      EXPECT_EQ(a.depth.height, b.depth.height);
      EXPECT_EQ(a.color.width, b.color.width);
      EXPECT_EQ(a.color.height, b.color.height);
      EXPECT_DOUBLE_EQ(a.depth.fx, b.depth.fx);
      EXPECT_DOUBLE_EQ(a.depth.cx, b.depth.cx);
      EXPECT_DOUBLE_EQ(a.color.fx, b.color.fx);
      EXPECT_DOUBLE_EQ(a.color.cy, b.color.cy);
      EXPECT_DOUBLE_EQ(a.depth_unit_m, b.depth_unit_m);
      EXPECT_LT((a.world_T_depth.matrix() - b.world_T_depth.matrix()).cwiseAbs().maxCoeff(), 1e-9) << file << " " << a.id;
      EXPECT_LT((a.color_T_depth.matrix() - b.color_T_depth.matrix()).cwiseAbs().maxCoeff(), 1e-12);
    }
  }
  // The layout the issue asks for: ring radius ~2 m, heights 0.9-2.0 m, looking at the centre.
  for (const calib::Sensor& s : MakeStudio8Rig().sensors) {
    const Eigen::Vector3d c = s.world_T_depth.translation();
    EXPECT_NEAR(std::hypot(c.x(), c.z()), 2.0, 1e-9);
    EXPECT_GE(c.y(), 0.9);
    EXPECT_LE(c.y(), 2.0);
    const Eigen::Vector3d axis = s.world_T_depth.linear().col(2);
    EXPECT_GT(axis.dot((Eigen::Vector3d(0, 1, 0) - c).normalized()), 1 - 1e-9);
    EXPECT_NEAR(s.world_T_depth.linear().col(0).y(), 0.0, 1e-12) << "image x axis horizontal";
  }
}

TEST(StudioSimulatorTest, SimulateSequenceWritesAReadableV1Sequence) {
  testing::ScratchDir dir;
  StudioSimulatorOptions o;
  o.drop_rate = 0.2;
  auto sim = MakeSim(o, Studio8Size::kSmall);
  ASSERT_NE(sim, nullptr);
  SimulateSequenceOptions so;
  so.frames = 3;
  so.name = "test-walk";
  int64_t calls = 0;
  so.progress = [&](int64_t done, int64_t total) { EXPECT_EQ(++calls, done); EXPECT_EQ(total, 3); };
  ASSERT_OK(SimulateSequence(sim.get(), dir / "seq", so));
  EXPECT_EQ(calls, 3);
  ASSERT_OK_AND_ASSIGN(auto reader, SequenceReader::Open(dir / "seq"));
  EXPECT_EQ(reader->info().frame_count, 3);
  EXPECT_EQ(reader->info().name, "test-walk");
  ASSERT_TRUE(reader->HasGroundTruthMeshes());
  // What was written is what the simulator renders (same seed, fresh simulator).
  auto again = MakeSim(o, Studio8Size::kSmall);
  for (int64_t f = 0; f < 3; ++f) {
    ASSERT_OK_AND_ASSIGN(SimulatedFrame expected, again->Render(f));
    ASSERT_OK_AND_ASSIGN(FrameSet read, reader->ReadFrameSet(f));
    ASSERT_EQ(read.frames.size(), expected.frame_set.frames.size());
    for (const Frame& e : expected.frame_set.frames) {
      const Frame* r = read.ForSensor(e.sensor_index);
      ASSERT_NE(r, nullptr);
      EXPECT_EQ(r->stamp_ns, e.stamp_ns);
      EXPECT_EQ(r->depth.counts.pixels(), e.depth.counts.pixels());
      EXPECT_TRUE(r->color.pixels() == e.color.pixels());
    }
    ASSERT_OK_AND_ASSIGN(TriangleMesh gt, reader->ReadGroundTruthMesh(f));
    ASSERT_EQ(gt.vertices.size(), expected.ground_truth.vertices.size());
    for (size_t i = 0; i < gt.vertices.size(); i += 50) EXPECT_EQ(gt.vertices[i], expected.ground_truth.vertices[i]);
  }
}

TEST(StudioSimulatorTest, InvalidOptionsAreRejected) {
  auto subject = MakeSubject("cesiumman", testing::SourceDir());
  ASSERT_TRUE(subject.ok());
  StudioSimulatorOptions o;
  o.drop_rate = 1.5;
  auto r = StudioSimulator::Create(MakeStudio8Rig(), std::move(subject).value(), o);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("drop rate"), std::string::npos);
}

}  // namespace
}  // namespace holocap::capture
