#include "metrics_json.hpp"

namespace dslo::tools {

nlohmann::json metrics_json(const KittiMetrics& k, const AteRpe& a, std::size_t frames) {
  nlohmann::json j;
  j["frames"] = frames;
  j["trajectory_length_m"] = k.trajectory_length_m;
  j["segments"] = k.segments.size();
  j["rte_pct"] = k.has_segments() ? nlohmann::json(k.t_err_pct) : nlohmann::json();
  j["rre_deg_per_100m"] =
      k.has_segments() ? nlohmann::json(k.r_err_deg_per_100m) : nlohmann::json();
  j["ate_rmse_m"] = a.ate_rmse_m;
  j["rpe_trans_rmse_m"] = a.rpe_trans_rmse_m;
  j["rpe_rot_rmse_deg"] = a.rpe_rot_rmse_deg;
  nlohmann::json rows = nlohmann::json::array();
  for (const auto& r : k.per_length) {
    rows.push_back({{"length_m", r.length_m},
                    {"segments", r.segments},
                    {"rte_pct", r.t_err_pct},
                    {"rre_deg_per_100m", r.r_err_deg_per_100m}});
  }
  j["per_length"] = rows;
  return j;
}

}  // namespace dslo::tools
