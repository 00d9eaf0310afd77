#include "core/mesh_manifest.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "support/test_env.h"

namespace holocap {
namespace {

using ::testing::HasSubstr;

TEST(MeshManifestTest, RoundTrip) {
  testing::ScratchDir dir;
  MeshManifest m;
  m.fps = 29.97;
  for (int f : {0, 1, 5}) m.frames.push_back({f, "mesh/00000" + std::to_string(f) + ".ply"});
  const std::string path = (dir / "manifest.json").string();
  ASSERT_OK(WriteMeshManifest(m, path));
  ASSERT_OK_AND_ASSIGN(MeshManifest back, ReadMeshManifest(path));
  EXPECT_EQ(back.fps, m.fps);
  ASSERT_EQ(back.frames.size(), 3u);
  for (size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(back.frames[i].frame, m.frames[i].frame);
    EXPECT_EQ(back.frames[i].file, m.frames[i].file);
  }
  EXPECT_THAT(testing::ReadFile(path), HasSubstr("\"format\": \"holocap-meshes\""));
}

TEST(MeshManifestTest, ErrorsNameFileAndField) {
  struct Case {
    std::string json, field;
  };
  const std::vector<Case> cases = {
      {R"({"format":"holocap-meshes","version":1,"fps":30,"frames":[{"frame":0,"file":"a.ply"},
          {"frame":1,"file":"b.ply"},{"frame":2,"file":"c.ply"},{"frame":3,"file":7}]})",
       "frames[3].file: expected a string"},
      {R"({"format":"holocap-mesh","version":1,"fps":30,"frames":[]})", "format: expected \"holocap-meshes\""},
      {R"({"format":"holocap-meshes","version":2,"fps":30,"frames":[]})", "version: expected 1"},
      {R"({"format":"holocap-meshes","version":1,"frames":[]})", "fps: missing"},
      {R"({"format":"holocap-meshes","version":1,"fps":-1,"frames":[]})", "fps: expected a positive number"},
      {R"({"format":"holocap-meshes","version":1,"fps":30,"frames":{}})", "frames: expected an array"},
      {R"({"format":"holocap-meshes","version":1,"fps":30,"frames":[{"file":"a.ply"}]})", "frames[0].frame: missing"},
      {R"({"format":"holocap-meshes","version":1,"fps":30,"frames":[{"frame":0,"file":"a"},{"frame":0,"file":"b"}]})",
       "frames[1].frame: frame 0 is listed twice"},
      {R"({"format":"holocap-meshes","version":1,"fps":30,"frames":[{"frame":0,"file":"../x.ply"}]})",
       "frames[0].file: '../x.ply' leaves the output folder"},
      {"{\"format\": \"holocap-meshes\",\n \"version\": 1,\n \"fps\": 30,,\n}", "manifest.json:3: malformed JSON"},
  };
  testing::ScratchDir dir;
  const std::string path = (dir / "manifest.json").string();
  for (const Case& c : cases) {
    testing::WriteFile(path, c.json);
    Result<MeshManifest> r = ReadMeshManifest(path);
    ASSERT_FALSE(r.ok()) << c.json;
    EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument) << c.json;
    EXPECT_THAT(r.status().message(), HasSubstr(path)) << c.json;
    EXPECT_THAT(r.status().message(), HasSubstr(c.field)) << c.json;
  }
  EXPECT_EQ(ReadMeshManifest((dir / "none.json").string()).status().code(), StatusCode::kNotFound);
}

TEST(MeshManifestTest, WriteRejectsBadEntries) {
  testing::ScratchDir dir;
  MeshManifest m;
  m.frames = {{0, "/abs/0.ply"}};
  EXPECT_EQ(WriteMeshManifest(m, (dir / "m.json").string()).code(), StatusCode::kInvalidArgument);
  m.frames = {{0, "a.ply"}, {0, "b.ply"}};
  EXPECT_EQ(WriteMeshManifest(m, (dir / "m.json").string()).code(), StatusCode::kInvalidArgument);
  m.frames = {{0, "a.ply"}};
  EXPECT_EQ(WriteMeshManifest(m, (dir / "no_dir" / "m.json").string()).code(), StatusCode::kDataLoss);
}

}  // namespace
}  // namespace holocap
