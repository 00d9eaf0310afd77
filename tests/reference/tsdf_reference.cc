#include "reference/tsdf_reference.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <tuple>

namespace holocap::reference {
namespace {

constexpr double kBoxEps = 1e-4;       // brick units (4 µm at 5 mm voxels): ≫ float rounding of the DDA
constexpr double kPixelEps = 2e-4;     // pixels (float projection error is ~2e-5 px)
constexpr double kTruncEps = 1e-5;     // metres
constexpr double kMaxRenderDepth = 4.0;  // metres: a sensor's range; grazing planes end there

// Bourke's triangle table (Polygonising a scalar field, 1994), the same published table the
// kernel uses; corner and edge numbering below.
const int kTriTable[256][16] = {
    {-1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {0, 8, 3, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {0, 1, 9, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {1, 8, 3, 9, 8, 1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {1, 2, 10, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {0, 8, 3, 1, 2, 10, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {9, 2, 10, 0, 2, 9, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {2, 8, 3, 2, 10, 8, 10, 9, 8, -1, -1, -1, -1, -1, -1, -1},
    {3, 11, 2, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {0, 11, 2, 8, 11, 0, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {1, 9, 0, 2, 3, 11, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {1, 11, 2, 1, 9, 11, 9, 8, 11, -1, -1, -1, -1, -1, -1, -1},
    {3, 10, 1, 11, 10, 3, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {0, 10, 1, 0, 8, 10, 8, 11, 10, -1, -1, -1, -1, -1, -1, -1},
    {3, 9, 0, 3, 11, 9, 11, 10, 9, -1, -1, -1, -1, -1, -1, -1},
    {9, 8, 10, 10, 8, 11, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {4, 7, 8, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {4, 3, 0, 7, 3, 4, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {0, 1, 9, 8, 4, 7, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {4, 1, 9, 4, 7, 1, 7, 3, 1, -1, -1, -1, -1, -1, -1, -1},
    {1, 2, 10, 8, 4, 7, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {3, 4, 7, 3, 0, 4, 1, 2, 10, -1, -1, -1, -1, -1, -1, -1},
    {9, 2, 10, 9, 0, 2, 8, 4, 7, -1, -1, -1, -1, -1, -1, -1},
    {2, 10, 9, 2, 9, 7, 2, 7, 3, 7, 9, 4, -1, -1, -1, -1},
    {8, 4, 7, 3, 11, 2, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {11, 4, 7, 11, 2, 4, 2, 0, 4, -1, -1, -1, -1, -1, -1, -1},
    {9, 0, 1, 8, 4, 7, 2, 3, 11, -1, -1, -1, -1, -1, -1, -1},
    {4, 7, 11, 9, 4, 11, 9, 11, 2, 9, 2, 1, -1, -1, -1, -1},
    {3, 10, 1, 3, 11, 10, 7, 8, 4, -1, -1, -1, -1, -1, -1, -1},
    {1, 11, 10, 1, 4, 11, 1, 0, 4, 7, 11, 4, -1, -1, -1, -1},
    {4, 7, 8, 9, 0, 11, 9, 11, 10, 11, 0, 3, -1, -1, -1, -1},
    {4, 7, 11, 4, 11, 9, 9, 11, 10, -1, -1, -1, -1, -1, -1, -1},
    {9, 5, 4, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {9, 5, 4, 0, 8, 3, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {0, 5, 4, 1, 5, 0, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {8, 5, 4, 8, 3, 5, 3, 1, 5, -1, -1, -1, -1, -1, -1, -1},
    {1, 2, 10, 9, 5, 4, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {3, 0, 8, 1, 2, 10, 4, 9, 5, -1, -1, -1, -1, -1, -1, -1},
    {5, 2, 10, 5, 4, 2, 4, 0, 2, -1, -1, -1, -1, -1, -1, -1},
    {2, 10, 5, 3, 2, 5, 3, 5, 4, 3, 4, 8, -1, -1, -1, -1},
    {9, 5, 4, 2, 3, 11, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {0, 11, 2, 0, 8, 11, 4, 9, 5, -1, -1, -1, -1, -1, -1, -1},
    {0, 5, 4, 0, 1, 5, 2, 3, 11, -1, -1, -1, -1, -1, -1, -1},
    {2, 1, 5, 2, 5, 8, 2, 8, 11, 4, 8, 5, -1, -1, -1, -1},
    {10, 3, 11, 10, 1, 3, 9, 5, 4, -1, -1, -1, -1, -1, -1, -1},
    {4, 9, 5, 0, 8, 1, 8, 10, 1, 8, 11, 10, -1, -1, -1, -1},
    {5, 4, 0, 5, 0, 11, 5, 11, 10, 11, 0, 3, -1, -1, -1, -1},
    {5, 4, 8, 5, 8, 10, 10, 8, 11, -1, -1, -1, -1, -1, -1, -1},
    {9, 7, 8, 5, 7, 9, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {9, 3, 0, 9, 5, 3, 5, 7, 3, -1, -1, -1, -1, -1, -1, -1},
    {0, 7, 8, 0, 1, 7, 1, 5, 7, -1, -1, -1, -1, -1, -1, -1},
    {1, 5, 3, 3, 5, 7, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {9, 7, 8, 9, 5, 7, 10, 1, 2, -1, -1, -1, -1, -1, -1, -1},
    {10, 1, 2, 9, 5, 0, 5, 3, 0, 5, 7, 3, -1, -1, -1, -1},
    {8, 0, 2, 8, 2, 5, 8, 5, 7, 10, 5, 2, -1, -1, -1, -1},
    {2, 10, 5, 2, 5, 3, 3, 5, 7, -1, -1, -1, -1, -1, -1, -1},
    {7, 9, 5, 7, 8, 9, 3, 11, 2, -1, -1, -1, -1, -1, -1, -1},
    {9, 5, 7, 9, 7, 2, 9, 2, 0, 2, 7, 11, -1, -1, -1, -1},
    {2, 3, 11, 0, 1, 8, 1, 7, 8, 1, 5, 7, -1, -1, -1, -1},
    {11, 2, 1, 11, 1, 7, 7, 1, 5, -1, -1, -1, -1, -1, -1, -1},
    {9, 5, 8, 8, 5, 7, 10, 1, 3, 10, 3, 11, -1, -1, -1, -1},
    {5, 7, 0, 5, 0, 9, 7, 11, 0, 1, 0, 10, 11, 10, 0, -1},
    {11, 10, 0, 11, 0, 3, 10, 5, 0, 8, 0, 7, 5, 7, 0, -1},
    {11, 10, 5, 7, 11, 5, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {10, 6, 5, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {0, 8, 3, 5, 10, 6, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {9, 0, 1, 5, 10, 6, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {1, 8, 3, 1, 9, 8, 5, 10, 6, -1, -1, -1, -1, -1, -1, -1},
    {1, 6, 5, 2, 6, 1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {1, 6, 5, 1, 2, 6, 3, 0, 8, -1, -1, -1, -1, -1, -1, -1},
    {9, 6, 5, 9, 0, 6, 0, 2, 6, -1, -1, -1, -1, -1, -1, -1},
    {5, 9, 8, 5, 8, 2, 5, 2, 6, 3, 2, 8, -1, -1, -1, -1},
    {2, 3, 11, 10, 6, 5, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {11, 0, 8, 11, 2, 0, 10, 6, 5, -1, -1, -1, -1, -1, -1, -1},
    {0, 1, 9, 2, 3, 11, 5, 10, 6, -1, -1, -1, -1, -1, -1, -1},
    {5, 10, 6, 1, 9, 2, 9, 11, 2, 9, 8, 11, -1, -1, -1, -1},
    {6, 3, 11, 6, 5, 3, 5, 1, 3, -1, -1, -1, -1, -1, -1, -1},
    {0, 8, 11, 0, 11, 5, 0, 5, 1, 5, 11, 6, -1, -1, -1, -1},
    {3, 11, 6, 0, 3, 6, 0, 6, 5, 0, 5, 9, -1, -1, -1, -1},
    {6, 5, 9, 6, 9, 11, 11, 9, 8, -1, -1, -1, -1, -1, -1, -1},
    {5, 10, 6, 4, 7, 8, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {4, 3, 0, 4, 7, 3, 6, 5, 10, -1, -1, -1, -1, -1, -1, -1},
    {1, 9, 0, 5, 10, 6, 8, 4, 7, -1, -1, -1, -1, -1, -1, -1},
    {10, 6, 5, 1, 9, 7, 1, 7, 3, 7, 9, 4, -1, -1, -1, -1},
    {6, 1, 2, 6, 5, 1, 4, 7, 8, -1, -1, -1, -1, -1, -1, -1},
    {1, 2, 5, 5, 2, 6, 3, 0, 4, 3, 4, 7, -1, -1, -1, -1},
    {8, 4, 7, 9, 0, 5, 0, 6, 5, 0, 2, 6, -1, -1, -1, -1},
    {7, 3, 9, 7, 9, 4, 3, 2, 9, 5, 9, 6, 2, 6, 9, -1},
    {3, 11, 2, 7, 8, 4, 10, 6, 5, -1, -1, -1, -1, -1, -1, -1},
    {5, 10, 6, 4, 7, 2, 4, 2, 0, 2, 7, 11, -1, -1, -1, -1},
    {0, 1, 9, 4, 7, 8, 2, 3, 11, 5, 10, 6, -1, -1, -1, -1},
    {9, 2, 1, 9, 11, 2, 9, 4, 11, 7, 11, 4, 5, 10, 6, -1},
    {8, 4, 7, 3, 11, 5, 3, 5, 1, 5, 11, 6, -1, -1, -1, -1},
    {5, 1, 11, 5, 11, 6, 1, 0, 11, 7, 11, 4, 0, 4, 11, -1},
    {0, 5, 9, 0, 6, 5, 0, 3, 6, 11, 6, 3, 8, 4, 7, -1},
    {6, 5, 9, 6, 9, 11, 4, 7, 9, 7, 11, 9, -1, -1, -1, -1},
    {10, 4, 9, 6, 4, 10, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {4, 10, 6, 4, 9, 10, 0, 8, 3, -1, -1, -1, -1, -1, -1, -1},
    {10, 0, 1, 10, 6, 0, 6, 4, 0, -1, -1, -1, -1, -1, -1, -1},
    {8, 3, 1, 8, 1, 6, 8, 6, 4, 6, 1, 10, -1, -1, -1, -1},
    {1, 4, 9, 1, 2, 4, 2, 6, 4, -1, -1, -1, -1, -1, -1, -1},
    {3, 0, 8, 1, 2, 9, 2, 4, 9, 2, 6, 4, -1, -1, -1, -1},
    {0, 2, 4, 4, 2, 6, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {8, 3, 2, 8, 2, 4, 4, 2, 6, -1, -1, -1, -1, -1, -1, -1},
    {10, 4, 9, 10, 6, 4, 11, 2, 3, -1, -1, -1, -1, -1, -1, -1},
    {0, 8, 2, 2, 8, 11, 4, 9, 10, 4, 10, 6, -1, -1, -1, -1},
    {3, 11, 2, 0, 1, 6, 0, 6, 4, 6, 1, 10, -1, -1, -1, -1},
    {6, 4, 1, 6, 1, 10, 4, 8, 1, 2, 1, 11, 8, 11, 1, -1},
    {9, 6, 4, 9, 3, 6, 9, 1, 3, 11, 6, 3, -1, -1, -1, -1},
    {8, 11, 1, 8, 1, 0, 11, 6, 1, 9, 1, 4, 6, 4, 1, -1},
    {3, 11, 6, 3, 6, 0, 0, 6, 4, -1, -1, -1, -1, -1, -1, -1},
    {6, 4, 8, 11, 6, 8, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {7, 10, 6, 7, 8, 10, 8, 9, 10, -1, -1, -1, -1, -1, -1, -1},
    {0, 7, 3, 0, 10, 7, 0, 9, 10, 6, 7, 10, -1, -1, -1, -1},
    {10, 6, 7, 1, 10, 7, 1, 7, 8, 1, 8, 0, -1, -1, -1, -1},
    {10, 6, 7, 10, 7, 1, 1, 7, 3, -1, -1, -1, -1, -1, -1, -1},
    {1, 2, 6, 1, 6, 8, 1, 8, 9, 8, 6, 7, -1, -1, -1, -1},
    {2, 6, 9, 2, 9, 1, 6, 7, 9, 0, 9, 3, 7, 3, 9, -1},
    {7, 8, 0, 7, 0, 6, 6, 0, 2, -1, -1, -1, -1, -1, -1, -1},
    {7, 3, 2, 6, 7, 2, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {2, 3, 11, 10, 6, 8, 10, 8, 9, 8, 6, 7, -1, -1, -1, -1},
    {2, 0, 7, 2, 7, 11, 0, 9, 7, 6, 7, 10, 9, 10, 7, -1},
    {1, 8, 0, 1, 7, 8, 1, 10, 7, 6, 7, 10, 2, 3, 11, -1},
    {11, 2, 1, 11, 1, 7, 10, 6, 1, 6, 7, 1, -1, -1, -1, -1},
    {8, 9, 6, 8, 6, 7, 9, 1, 6, 11, 6, 3, 1, 3, 6, -1},
    {0, 9, 1, 11, 6, 7, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {7, 8, 0, 7, 0, 6, 3, 11, 0, 11, 6, 0, -1, -1, -1, -1},
    {7, 11, 6, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {7, 6, 11, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {3, 0, 8, 11, 7, 6, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {0, 1, 9, 11, 7, 6, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {8, 1, 9, 8, 3, 1, 11, 7, 6, -1, -1, -1, -1, -1, -1, -1},
    {10, 1, 2, 6, 11, 7, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {1, 2, 10, 3, 0, 8, 6, 11, 7, -1, -1, -1, -1, -1, -1, -1},
    {2, 9, 0, 2, 10, 9, 6, 11, 7, -1, -1, -1, -1, -1, -1, -1},
    {6, 11, 7, 2, 10, 3, 10, 8, 3, 10, 9, 8, -1, -1, -1, -1},
    {7, 2, 3, 6, 2, 7, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {7, 0, 8, 7, 6, 0, 6, 2, 0, -1, -1, -1, -1, -1, -1, -1},
    {2, 7, 6, 2, 3, 7, 0, 1, 9, -1, -1, -1, -1, -1, -1, -1},
    {1, 6, 2, 1, 8, 6, 1, 9, 8, 8, 7, 6, -1, -1, -1, -1},
    {10, 7, 6, 10, 1, 7, 1, 3, 7, -1, -1, -1, -1, -1, -1, -1},
    {10, 7, 6, 1, 7, 10, 1, 8, 7, 1, 0, 8, -1, -1, -1, -1},
    {0, 3, 7, 0, 7, 10, 0, 10, 9, 6, 10, 7, -1, -1, -1, -1},
    {7, 6, 10, 7, 10, 8, 8, 10, 9, -1, -1, -1, -1, -1, -1, -1},
    {6, 8, 4, 11, 8, 6, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {3, 6, 11, 3, 0, 6, 0, 4, 6, -1, -1, -1, -1, -1, -1, -1},
    {8, 6, 11, 8, 4, 6, 9, 0, 1, -1, -1, -1, -1, -1, -1, -1},
    {9, 4, 6, 9, 6, 3, 9, 3, 1, 11, 3, 6, -1, -1, -1, -1},
    {6, 8, 4, 6, 11, 8, 2, 10, 1, -1, -1, -1, -1, -1, -1, -1},
    {1, 2, 10, 3, 0, 11, 0, 6, 11, 0, 4, 6, -1, -1, -1, -1},
    {4, 11, 8, 4, 6, 11, 0, 2, 9, 2, 10, 9, -1, -1, -1, -1},
    {10, 9, 3, 10, 3, 2, 9, 4, 3, 11, 3, 6, 4, 6, 3, -1},
    {8, 2, 3, 8, 4, 2, 4, 6, 2, -1, -1, -1, -1, -1, -1, -1},
    {0, 4, 2, 4, 6, 2, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {1, 9, 0, 2, 3, 4, 2, 4, 6, 4, 3, 8, -1, -1, -1, -1},
    {1, 9, 4, 1, 4, 2, 2, 4, 6, -1, -1, -1, -1, -1, -1, -1},
    {8, 1, 3, 8, 6, 1, 8, 4, 6, 6, 10, 1, -1, -1, -1, -1},
    {10, 1, 0, 10, 0, 6, 6, 0, 4, -1, -1, -1, -1, -1, -1, -1},
    {4, 6, 3, 4, 3, 8, 6, 10, 3, 0, 3, 9, 10, 9, 3, -1},
    {10, 9, 4, 6, 10, 4, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {4, 9, 5, 7, 6, 11, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {0, 8, 3, 4, 9, 5, 11, 7, 6, -1, -1, -1, -1, -1, -1, -1},
    {5, 0, 1, 5, 4, 0, 7, 6, 11, -1, -1, -1, -1, -1, -1, -1},
    {11, 7, 6, 8, 3, 4, 3, 5, 4, 3, 1, 5, -1, -1, -1, -1},
    {9, 5, 4, 10, 1, 2, 7, 6, 11, -1, -1, -1, -1, -1, -1, -1},
    {6, 11, 7, 1, 2, 10, 0, 8, 3, 4, 9, 5, -1, -1, -1, -1},
    {7, 6, 11, 5, 4, 10, 4, 2, 10, 4, 0, 2, -1, -1, -1, -1},
    {3, 4, 8, 3, 5, 4, 3, 2, 5, 10, 5, 2, 11, 7, 6, -1},
    {7, 2, 3, 7, 6, 2, 5, 4, 9, -1, -1, -1, -1, -1, -1, -1},
    {9, 5, 4, 0, 8, 6, 0, 6, 2, 6, 8, 7, -1, -1, -1, -1},
    {3, 6, 2, 3, 7, 6, 1, 5, 0, 5, 4, 0, -1, -1, -1, -1},
    {6, 2, 8, 6, 8, 7, 2, 1, 8, 4, 8, 5, 1, 5, 8, -1},
    {9, 5, 4, 10, 1, 6, 1, 7, 6, 1, 3, 7, -1, -1, -1, -1},
    {1, 6, 10, 1, 7, 6, 1, 0, 7, 8, 7, 0, 9, 5, 4, -1},
    {4, 0, 10, 4, 10, 5, 0, 3, 10, 6, 10, 7, 3, 7, 10, -1},
    {7, 6, 10, 7, 10, 8, 5, 4, 10, 4, 8, 10, -1, -1, -1, -1},
    {6, 9, 5, 6, 11, 9, 11, 8, 9, -1, -1, -1, -1, -1, -1, -1},
    {3, 6, 11, 0, 6, 3, 0, 5, 6, 0, 9, 5, -1, -1, -1, -1},
    {0, 11, 8, 0, 5, 11, 0, 1, 5, 5, 6, 11, -1, -1, -1, -1},
    {6, 11, 3, 6, 3, 5, 5, 3, 1, -1, -1, -1, -1, -1, -1, -1},
    {1, 2, 10, 9, 5, 11, 9, 11, 8, 11, 5, 6, -1, -1, -1, -1},
    {0, 11, 3, 0, 6, 11, 0, 9, 6, 5, 6, 9, 1, 2, 10, -1},
    {11, 8, 5, 11, 5, 6, 8, 0, 5, 10, 5, 2, 0, 2, 5, -1},
    {6, 11, 3, 6, 3, 5, 2, 10, 3, 10, 5, 3, -1, -1, -1, -1},
    {5, 8, 9, 5, 2, 8, 5, 6, 2, 3, 8, 2, -1, -1, -1, -1},
    {9, 5, 6, 9, 6, 0, 0, 6, 2, -1, -1, -1, -1, -1, -1, -1},
    {1, 5, 8, 1, 8, 0, 5, 6, 8, 3, 8, 2, 6, 2, 8, -1},
    {1, 5, 6, 2, 1, 6, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {1, 3, 6, 1, 6, 10, 3, 8, 6, 5, 6, 9, 8, 9, 6, -1},
    {10, 1, 0, 10, 0, 6, 9, 5, 0, 5, 6, 0, -1, -1, -1, -1},
    {0, 3, 8, 5, 6, 10, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {10, 5, 6, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {11, 5, 10, 7, 5, 11, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {11, 5, 10, 11, 7, 5, 8, 3, 0, -1, -1, -1, -1, -1, -1, -1},
    {5, 11, 7, 5, 10, 11, 1, 9, 0, -1, -1, -1, -1, -1, -1, -1},
    {10, 7, 5, 10, 11, 7, 9, 8, 1, 8, 3, 1, -1, -1, -1, -1},
    {11, 1, 2, 11, 7, 1, 7, 5, 1, -1, -1, -1, -1, -1, -1, -1},
    {0, 8, 3, 1, 2, 7, 1, 7, 5, 7, 2, 11, -1, -1, -1, -1},
    {9, 7, 5, 9, 2, 7, 9, 0, 2, 2, 11, 7, -1, -1, -1, -1},
    {7, 5, 2, 7, 2, 11, 5, 9, 2, 3, 2, 8, 9, 8, 2, -1},
    {2, 5, 10, 2, 3, 5, 3, 7, 5, -1, -1, -1, -1, -1, -1, -1},
    {8, 2, 0, 8, 5, 2, 8, 7, 5, 10, 2, 5, -1, -1, -1, -1},
    {9, 0, 1, 5, 10, 3, 5, 3, 7, 3, 10, 2, -1, -1, -1, -1},
    {9, 8, 2, 9, 2, 1, 8, 7, 2, 10, 2, 5, 7, 5, 2, -1},
    {1, 3, 5, 3, 7, 5, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {0, 8, 7, 0, 7, 1, 1, 7, 5, -1, -1, -1, -1, -1, -1, -1},
    {9, 0, 3, 9, 3, 5, 5, 3, 7, -1, -1, -1, -1, -1, -1, -1},
    {9, 8, 7, 5, 9, 7, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {5, 8, 4, 5, 10, 8, 10, 11, 8, -1, -1, -1, -1, -1, -1, -1},
    {5, 0, 4, 5, 11, 0, 5, 10, 11, 11, 3, 0, -1, -1, -1, -1},
    {0, 1, 9, 8, 4, 10, 8, 10, 11, 10, 4, 5, -1, -1, -1, -1},
    {10, 11, 4, 10, 4, 5, 11, 3, 4, 9, 4, 1, 3, 1, 4, -1},
    {2, 5, 1, 2, 8, 5, 2, 11, 8, 4, 5, 8, -1, -1, -1, -1},
    {0, 4, 11, 0, 11, 3, 4, 5, 11, 2, 11, 1, 5, 1, 11, -1},
    {0, 2, 5, 0, 5, 9, 2, 11, 5, 4, 5, 8, 11, 8, 5, -1},
    {9, 4, 5, 2, 11, 3, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {2, 5, 10, 3, 5, 2, 3, 4, 5, 3, 8, 4, -1, -1, -1, -1},
    {5, 10, 2, 5, 2, 4, 4, 2, 0, -1, -1, -1, -1, -1, -1, -1},
    {3, 10, 2, 3, 5, 10, 3, 8, 5, 4, 5, 8, 0, 1, 9, -1},
    {5, 10, 2, 5, 2, 4, 1, 9, 2, 9, 4, 2, -1, -1, -1, -1},
    {8, 4, 5, 8, 5, 3, 3, 5, 1, -1, -1, -1, -1, -1, -1, -1},
    {0, 4, 5, 1, 0, 5, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {8, 4, 5, 8, 5, 3, 9, 0, 5, 0, 3, 5, -1, -1, -1, -1},
    {9, 4, 5, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {4, 11, 7, 4, 9, 11, 9, 10, 11, -1, -1, -1, -1, -1, -1, -1},
    {0, 8, 3, 4, 9, 7, 9, 11, 7, 9, 10, 11, -1, -1, -1, -1},
    {1, 10, 11, 1, 11, 4, 1, 4, 0, 7, 4, 11, -1, -1, -1, -1},
    {3, 1, 4, 3, 4, 8, 1, 10, 4, 7, 4, 11, 10, 11, 4, -1},
    {4, 11, 7, 9, 11, 4, 9, 2, 11, 9, 1, 2, -1, -1, -1, -1},
    {9, 7, 4, 9, 11, 7, 9, 1, 11, 2, 11, 1, 0, 8, 3, -1},
    {11, 7, 4, 11, 4, 2, 2, 4, 0, -1, -1, -1, -1, -1, -1, -1},
    {11, 7, 4, 11, 4, 2, 8, 3, 4, 3, 2, 4, -1, -1, -1, -1},
    {2, 9, 10, 2, 7, 9, 2, 3, 7, 7, 4, 9, -1, -1, -1, -1},
    {9, 10, 7, 9, 7, 4, 10, 2, 7, 8, 7, 0, 2, 0, 7, -1},
    {3, 7, 10, 3, 10, 2, 7, 4, 10, 1, 10, 0, 4, 0, 10, -1},
    {1, 10, 2, 8, 7, 4, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {4, 9, 1, 4, 1, 7, 7, 1, 3, -1, -1, -1, -1, -1, -1, -1},
    {4, 9, 1, 4, 1, 7, 0, 8, 1, 8, 7, 1, -1, -1, -1, -1},
    {4, 0, 3, 7, 4, 3, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {4, 8, 7, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {9, 10, 8, 10, 11, 8, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {3, 0, 9, 3, 9, 11, 11, 9, 10, -1, -1, -1, -1, -1, -1, -1},
    {0, 1, 10, 0, 10, 8, 8, 10, 11, -1, -1, -1, -1, -1, -1, -1},
    {3, 1, 10, 11, 3, 10, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {1, 2, 11, 1, 11, 9, 9, 11, 8, -1, -1, -1, -1, -1, -1, -1},
    {3, 0, 9, 3, 9, 11, 1, 2, 9, 2, 11, 9, -1, -1, -1, -1},
    {0, 2, 11, 8, 0, 11, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {3, 2, 11, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {2, 3, 8, 2, 8, 10, 10, 8, 9, -1, -1, -1, -1, -1, -1, -1},
    {9, 10, 2, 0, 9, 2, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {2, 3, 8, 2, 8, 10, 0, 1, 8, 1, 10, 8, -1, -1, -1, -1},
    {1, 10, 2, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {1, 3, 8, 9, 1, 8, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {0, 9, 1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {0, 3, 8, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
    {-1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},};
// Corner c of a cube: bit 0 x, then (Bourke's order) 0 (0,0,0) 1 (1,0,0) 2 (1,1,0) 3 (0,1,0) ...
const int kCorner[8][3] = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0}, {0, 0, 1}, {1, 0, 1}, {1, 1, 1}, {0, 1, 1}};
// Edge e joins corners kEdge[e][0] and kEdge[e][1].
const int kEdge[12][2] = {{0, 1}, {1, 2}, {3, 2}, {0, 3}, {4, 5}, {5, 6}, {7, 6}, {4, 7}, {0, 4}, {1, 5}, {2, 6}, {3, 7}};

RefView Blank(const Eigen::Isometry3d& world_T_depth, double fx, double fy, double cx, double cy, int w, int h) {
  RefView v;
  v.world_T_depth = world_T_depth;
  v.fx = fx, v.fy = fy, v.cx = cx, v.cy = cy, v.width = w, v.height = h;
  v.depth.assign(static_cast<size_t>(w) * h, 0.0f);
  v.normal.assign(v.depth.size(), Eigen::Vector3f::Zero());
  v.color.assign(v.depth.size(), 0u);
  v.has_color = true;
  return v;
}

// Does the segment q0 → q1 meet the axis-aligned box [lo, hi]? (slab test)
bool SegmentMeetsBox(const Eigen::Vector3d& q0, const Eigen::Vector3d& q1, const Eigen::Vector3d& lo,
                     const Eigen::Vector3d& hi) {
  double t0 = 0, t1 = 1;
  for (int k = 0; k < 3; ++k) {
    const double d = q1[k] - q0[k];
    if (std::abs(d) < 1e-15) {
      if (q0[k] < lo[k] || q0[k] > hi[k]) return false;
      continue;
    }
    double ta = (lo[k] - q0[k]) / d, tb = (hi[k] - q0[k]) / d;
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
    if (t0 > t1) return false;
  }
  return true;
}

bool NearHalf(double u) {
  const double f = u - std::floor(u);
  return std::abs(f - 0.5) < kPixelEps;
}

}  // namespace

RefView RenderSphere(const Eigen::Isometry3d& world_T_depth, double fx, double fy, double cx, double cy, int width,
                     int height, const Eigen::Vector3d& centre, double radius, uint32_t rgb) {
  RefView v = Blank(world_T_depth, fx, fy, cx, cy, width, height);
  const Eigen::Vector3d c = world_T_depth.inverse() * centre;  // camera frame
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x) {
      const Eigen::Vector3d ray((x - cx) / fx, (y - cy) / fy, 1.0);  // z = 1: the hit is ray·z
      // |ray·z − c|² = r²  →  a z² − 2 b z + (|c|² − r²) = 0
      const double a = ray.squaredNorm(), b = ray.dot(c), cc = c.squaredNorm() - radius * radius;
      const double disc = b * b - a * cc;
      if (disc <= 0) continue;
      const double z = (b - std::sqrt(disc)) / a;
      if (z <= 0) continue;
      const size_t i = static_cast<size_t>(y) * width + x;
      v.depth[i] = static_cast<float>(z);
      v.normal[i] = (ray * z - c).normalized().cast<float>();
      v.color[i] = rgb | (255u << 24);
    }
  return v;
}

RefView RenderPlane(const Eigen::Isometry3d& world_T_depth, double fx, double fy, double cx, double cy, int width,
                    int height, const Eigen::Vector3d& n, double offset, uint32_t rgb) {
  RefView v = Blank(world_T_depth, fx, fy, cx, cy, width, height);
  const Eigen::Vector3d nc = world_T_depth.linear().transpose() * n;  // camera frame
  const double oc = offset - n.dot(world_T_depth.translation());     // nc·p = oc in camera frame
  const Eigen::Vector3d facing = oc > 0 ? -nc : nc;                   // towards the camera (origin)
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x) {
      const Eigen::Vector3d ray((x - cx) / fx, (y - cy) / fy, 1.0);
      const double den = nc.dot(ray);
      if (std::abs(den) < 1e-12) continue;
      const double z = oc / den;
      if (z <= 0 || z > kMaxRenderDepth) continue;
      const size_t i = static_cast<size_t>(y) * width + x;
      v.depth[i] = static_cast<float>(z);
      v.normal[i] = facing.normalized().cast<float>();
      v.color[i] = rgb | (255u << 24);
    }
  return v;
}

Result<fusion::DeviceView> UploadView(const cl::Context& ctx, const RefView& view) {
  fusion::DeviceView out;
  out.world_T_depth = view.world_T_depth;
  out.has_color = view.has_color;
  fusion::ViewLevel& l = out.levels[0];
  l.width = view.width;
  l.height = view.height;
  l.camera = {};
  l.camera.fx = static_cast<float>(view.fx);
  l.camera.fy = static_cast<float>(view.fy);
  l.camera.cx = static_cast<float>(view.cx);
  l.camera.cy = static_cast<float>(view.cy);
  l.camera.width = view.width;
  l.camera.height = view.height;
  l.camera.unit_m = 0.001f;
  l.camera.max_depth_m = 1e6f;
  const size_t n = view.depth.size();
  HOLOCAP_ASSIGN_OR_RETURN(l.camera_buffer, cl::Buffer<cl::CameraParams>::Create(ctx, 1));
  HOLOCAP_RETURN_IF_ERROR(l.camera_buffer.Write(ctx, std::span<const cl::CameraParams>(&l.camera, 1)));
  HOLOCAP_ASSIGN_OR_RETURN(l.depth_m, cl::Buffer<cl_float>::Create(ctx, n));
  HOLOCAP_RETURN_IF_ERROR(l.depth_m.Write(ctx, view.depth));
  std::vector<cl::Float4> normal(n);
  for (size_t i = 0; i < n; ++i) {
    const Eigen::Vector3f& v = view.normal[i];
    normal[i] = {v.x(), v.y(), v.z(), v.isZero() ? 0.0f : 1.0f};
  }
  HOLOCAP_ASSIGN_OR_RETURN(l.normal, cl::Buffer<cl::Float4>::Create(ctx, n));
  HOLOCAP_RETURN_IF_ERROR(l.normal.Write(ctx, normal));
  HOLOCAP_ASSIGN_OR_RETURN(out.color, cl::Buffer<cl_uint>::Create(ctx, n));
  HOLOCAP_RETURN_IF_ERROR(out.color.Write(ctx, view.color));
  return out;
}

void ReferenceTsdf::TouchedBricks(const RefView& view, std::set<Eigen::Vector3i, Vec3iLess>* certain,
                                  std::set<Eigen::Vector3i, Vec3iLess>* possible) const {
  const double brick_m = rules_.voxel_m * fusion::kBrickSize;
  const double mu = rules_.truncation_m;
  const int s = rules_.allocation_stride;
  for (int y = 0; y < view.height; y += s)
    for (int x = 0; x < view.width; x += s) {
      const double d = view.depth[static_cast<size_t>(y) * view.width + x];
      if (!(d > 0)) continue;
      const Eigen::Vector3d ray((x - view.cx) / view.fx, (y - view.cy) / view.fy, 1.0);
      const Eigen::Vector3d q0 = view.world_T_depth * (ray * std::max(d - mu, 0.001)) / brick_m;
      const Eigen::Vector3d q1 = view.world_T_depth * (ray * (d + mu)) / brick_m;
      const Eigen::Vector3i lo = (q0.cwiseMin(q1).array() - kBoxEps).floor().cast<int>();
      const Eigen::Vector3i hi = (q0.cwiseMax(q1).array() + kBoxEps).floor().cast<int>();
      for (int bz = lo.z(); bz <= hi.z(); ++bz)
        for (int by = lo.y(); by <= hi.y(); ++by)
          for (int bx = lo.x(); bx <= hi.x(); ++bx) {
            const Eigen::Vector3d b(bx, by, bz);
            if (SegmentMeetsBox(q0, q1, b.array() - kBoxEps, b.array() + 1 + kBoxEps)) {
              possible->insert({bx, by, bz});
              if (SegmentMeetsBox(q0, q1, b.array() + kBoxEps, b.array() + 1 - kBoxEps)) certain->insert({bx, by, bz});
            }
          }
    }
}

std::set<Eigen::Vector3i, Vec3iLess> ReferenceTsdf::Integrate(const std::vector<RefView>& views) {
  std::set<Eigen::Vector3i, Vec3iLess> certain, possible;
  for (const RefView& v : views) TouchedBricks(v, &certain, &possible);
  const double mu = rules_.truncation_m;
  for (const Eigen::Vector3i& b : possible) {
    RefBrick& brick = bricks_[b];
    if (!certain.count(b)) brick.ambiguous = true;
    for (int i = 0; i < fusion::kBrickVoxels; ++i) {
      RefVoxel& vox = brick.voxels[i];
      const Eigen::Vector3d g(b.x() * 8 + (i & 7), b.y() * 8 + ((i >> 3) & 7), b.z() * 8 + (i >> 6));
      const Eigen::Vector3d pw = (g.array() + 0.5) * rules_.voxel_m;
      for (const RefView& view : views) {
        const Eigen::Vector3d pc = view.world_T_depth.inverse() * pw;
        if (!(pc.z() > 0)) continue;
        const double u = view.fx * pc.x() / pc.z() + view.cx;
        const double v = view.fy * pc.y() / pc.z() + view.cy;
        const bool border = NearHalf(u) || NearHalf(v);
        const int ui = static_cast<int>(std::floor(u + 0.5)), vi = static_cast<int>(std::floor(v + 0.5));
        if (ui < 0 || vi < 0 || ui >= view.width || vi >= view.height) {
          if (border) vox.ambiguous = true;
          continue;
        }
        const size_t pix = static_cast<size_t>(vi) * view.width + ui;
        const double d = view.depth[pix];
        if (border) vox.ambiguous = true;
        if (!(d > 0)) continue;
        const double sdf = d - pc.z();
        if (std::abs(sdf + mu) < kTruncEps || std::abs(sdf - mu) < kTruncEps) vox.ambiguous = true;
        if (sdf < -mu) continue;
        const bool band = sdf <= mu;
        double t, w;
        if (!band) {
          t = 1.0;
          w = rules_.free_space_weight;
        } else {
          const Eigen::Vector3f& n = view.normal[pix];
          if (n.isZero()) continue;
          const Eigen::Vector3d r = Eigen::Vector3d((ui - view.cx) / view.fx, (vi - view.cy) / view.fy, 1).normalized();
          const double c = std::max(0.0, -n.cast<double>().dot(r)) / rules_.incidence_ref;
          const double dr = rules_.distance_ref_m / d;
          t = sdf / mu;
          w = c * c * dr * dr;
        }
        if (!(w > 0)) continue;
        const double wsum = vox.weight + w;
        if (band && view.has_color && (view.color[pix] >> 24) == 255u) {
          const uint32_t co = view.color[pix];
          const std::array<int, 3> obs{static_cast<int>(co & 255u), static_cast<int>((co >> 8) & 255u),
                                       static_cast<int>((co >> 16) & 255u)};
          if (!vox.has_color || vox.weight == 0) {
            vox.rgb = obs;
          } else {
            const double wc = std::min<double>(vox.weight, rules_.color_max_weight);
            for (int k = 0; k < 3; ++k)
              vox.rgb[k] = static_cast<int>(
                  std::clamp(std::floor((vox.rgb[k] * wc + obs[k] * w) / (wc + w) + 0.5), 0.0, 255.0));
          }
          vox.has_color = true;
        }
        vox.tsdf = (vox.tsdf * vox.weight + t * w) / wsum;
        vox.weight = std::min(wsum, rules_.max_weight);
      }
    }
  }
  return certain;
}

TriangleMesh ReferenceMarchingCubes(const fusion::HostBricks& bricks, double voxel_m, double min_weight) {
  std::map<Eigen::Vector3i, size_t, Vec3iLess> index;
  for (size_t i = 0; i < bricks.coords.size(); ++i) index[bricks.coords[i]] = i;
  auto at = [&](const Eigen::Vector3i& g) -> const fusion::Voxel* {
    const Eigen::Vector3i b(static_cast<int>(std::floor(g.x() / 8.0)), static_cast<int>(std::floor(g.y() / 8.0)),
                            static_cast<int>(std::floor(g.z() / 8.0)));
    auto it = index.find(b);
    if (it == index.end()) return nullptr;
    const Eigen::Vector3i l = g - 8 * b;
    return &bricks.voxels[it->second * fusion::kBrickVoxels + (l.z() * 8 + l.y()) * 8 + l.x()];
  };
  TriangleMesh mesh;
  std::map<std::tuple<int, int, int, int>, int> welded;  // (voxel x, y, z, axis) → vertex id
  for (size_t bi = 0; bi < bricks.coords.size(); ++bi) {
    const Eigen::Vector3i& b = bricks.coords[bi];
    for (int z = 0; z < 8; ++z)
      for (int y = 0; y < 8; ++y)
        for (int x = 0; x < 8; ++x) {
          const Eigen::Vector3i g = 8 * b + Eigen::Vector3i(x, y, z);
          double t[8];
          int cube = 0;
          bool valid = true;
          for (int c = 0; c < 8 && valid; ++c) {
            const fusion::Voxel* v = at(g + Eigen::Vector3i(kCorner[c][0], kCorner[c][1], kCorner[c][2]));
            if (!v || !(v->weight > min_weight)) valid = false;
            else {
              t[c] = v->tsdf;
              if (t[c] < 0) cube |= 1 << c;
            }
          }
          if (!valid) continue;
          for (int k = 0; kTriTable[cube][k] >= 0; k += 3) {
            int id[3];
            for (int j = 0; j < 3; ++j) {
              const int e = kTriTable[cube][k + j];
              int c0 = kEdge[e][0], c1 = kEdge[e][1];
              Eigen::Vector3i p0(kCorner[c0][0], kCorner[c0][1], kCorner[c0][2]);
              Eigen::Vector3i p1(kCorner[c1][0], kCorner[c1][1], kCorner[c1][2]);
              if ((p1 - p0).sum() < 0) std::swap(p0, p1), std::swap(c0, c1);
              int axis = 0;
              while ((p1 - p0)[axis] == 0) ++axis;
              const Eigen::Vector3i owner = g + p0;
              const auto key = std::make_tuple(owner.x(), owner.y(), owner.z(), axis);
              auto it = welded.find(key);
              if (it == welded.end()) {
                const double f = t[c0] / (t[c0] - t[c1]);
                Eigen::Vector3d pos = owner.cast<double>().array() + 0.5;
                pos[axis] += f;
                mesh.vertices.push_back((pos * voxel_m).cast<float>());
                it = welded.emplace(key, static_cast<int>(mesh.vertices.size()) - 1).first;
              }
              id[j] = it->second;
            }
            mesh.triangles.push_back({id[0], id[2], id[1]});
          }
        }
  }
  return mesh;
}

}  // namespace holocap::reference
