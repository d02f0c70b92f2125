#pragma once
// The metrics as JSON, one schema for `dslo_eval --json` and dslo_run's results/metrics.json.
#include <cstddef>

#include <nlohmann/json.hpp>

#include "metrics.hpp"

namespace dslo::tools {

/// frames, trajectory_length_m, segments, rte_pct, rre_deg_per_100m, ate_rmse_m,
/// rpe_trans_rmse_m, rpe_rot_rmse_deg and the per_length table. RTE and RRE are null when the
/// trajectory is too short for any segment.
nlohmann::json metrics_json(const KittiMetrics& kitti, const AteRpe& ate, std::size_t frames);

}  // namespace dslo::tools
