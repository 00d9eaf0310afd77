// Camera trajectories in the TUM RGB-D format and the standard trajectory metrics: ATE (absolute
// trajectory error after rigid Umeyama alignment) and RPE (relative pose error between consecutive
// frames), as in the TUM benchmark's evaluate_ate.py / evaluate_rpe.py.
//
// TUM format: one pose per line, `timestamp tx ty tz qx qy qz qw` (seconds, metres, unit
// quaternion of world_R_sensor); `#` starts a comment line; blank lines are ignored.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(std::vector<TimedPose> gt, ReadTumTrajectory("SEQ/groundtruth/trajectory.txt"));
//   HOLOCAP_ASSIGN_OR_RETURN(std::vector<TimedPose> est, ReadTumTrajectory("est.txt"));
//   HOLOCAP_ASSIGN_OR_RETURN(AteResult ate, ComputeAte(gt, est));
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "core/se3.h"
#include "core/status.h"

namespace holocap {

// One pose of a moving sensor: world_T_sensor maps sensor-frame points to world (metres).
struct TimedPose {
  double timestamp_s = 0;
  Transform world_T_sensor = Transform::Identity();
};

// Errors: kNotFound for a missing file; kInvalidArgument naming "file:line" and the field for a
// line that does not hold 8 numbers or whose quaternion is not unit length (|q| off by more than
// 1e-2; smaller deviations from rounded files are normalised away).
Result<std::vector<TimedPose>> ReadTumTrajectory(const std::string& path);

// Writes one TUM line per pose with round-trip precision, atomically (path.tmp, then rename).
// Errors: kDataLoss when the file cannot be written.
Status WriteTumTrajectory(const std::vector<TimedPose>& poses, const std::string& path);

// Pairs (index into `a`, index into `b`) whose timestamps differ by at most `max_difference_s`,
// one-to-one, closest pairs first (TUM associate.py), returned sorted by a's timestamp.
std::vector<std::pair<size_t, size_t>> AssociateByTimestamp(const std::vector<TimedPose>& a,
                                                            const std::vector<TimedPose>& b,
                                                            double max_difference_s = 0.02);

struct TrajectoryMetricsOptions {
  double max_time_difference_s = 0.02;  // association window
};

struct AteResult {
  int64_t num_pairs = 0;
  double rmse_m = 0;
  double mean_m = 0;
  double median_m = 0;
  double max_m = 0;
  Transform ground_truth_T_estimate = Transform::Identity();  // the fitted rigid alignment
};

// Absolute trajectory error: positions of the estimate aligned to the ground truth with the
// least-squares rigid transform (Eigen::umeyama, no scale), then position differences.
// Errors: kInvalidArgument when fewer than 3 poses associate.
Result<AteResult> ComputeAte(const std::vector<TimedPose>& ground_truth, const std::vector<TimedPose>& estimate,
                             const TrajectoryMetricsOptions& options = {});

struct RpeResult {
  int64_t num_pairs = 0;  // number of consecutive-frame deltas compared
  double translation_rmse_m = 0;
  double translation_mean_m = 0;
  double rotation_rmse_deg = 0;
  double rotation_mean_deg = 0;
};

// Relative pose error per frame: for consecutive associated frames i, i+1 the error
// E = (G_i⁻¹ G_{i+1})⁻¹ (P_i⁻¹ P_{i+1}); reports |t(E)| and the rotation angle of E.
// Independent of any global alignment. Errors: kInvalidArgument when fewer than 2 poses associate.
Result<RpeResult> ComputeRpe(const std::vector<TimedPose>& ground_truth, const std::vector<TimedPose>& estimate,
                             const TrajectoryMetricsOptions& options = {});

}  // namespace holocap
