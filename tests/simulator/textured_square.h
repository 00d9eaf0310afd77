// Tests only: a textured square standing on the floor at the stage centre, facing ±z (both
// windings, so no camera culls it; FinishLoading sizes it to 1.75 m), for texture sampling and
// filtering tests.
#pragma once

#include <gtest/gtest.h>

#include <memory>

#include "capture/simulator/subject.h"

namespace holocap::capture {

// `texture` is set before FinishLoading, as every loader does.
class TexturedSquare final : public Subject {
 public:
  static std::unique_ptr<TexturedSquare> Create(ColorImage texture) {
    auto s = std::unique_ptr<TexturedSquare>(new TexturedSquare);
    s->name_ = "square";
    s->num_vertices_ = 4;
    s->triangles_ = {{0, 1, 2}, {0, 2, 3}, {0, 2, 1}, {0, 3, 2}};
    s->uvs_ = {{0, 1}, {1, 1}, {1, 0}, {0, 0}};
    s->triangle_textured_.assign(4, 1);
    s->texture_ = std::move(texture);
    EXPECT_TRUE(s->FinishLoading().ok());
    return s;
  }
  double duration_s() const override { return 0; }

 protected:
  void RawPositionsAt(double, std::vector<Eigen::Vector3f>* p) const override {
    *p = {{-0.5f, 0, 0}, {0.5f, 0, 0}, {0.5f, 1, 0}, {-0.5f, 1, 0}};
  }
};

inline std::unique_ptr<Subject> TexturedSquareForTest(ColorImage texture) { return TexturedSquare::Create(std::move(texture)); }

}  // namespace holocap::capture
