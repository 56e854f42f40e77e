// From sub-metrics to scores (docs/navsim_scoring.md §5.5, §5.8, §6.7, §6.8): EP normalisation against the
// PDM-Closed reference, the v2 human filter, and the PDMS / EPDMS weighted products.
#pragma once

#include "scoring/scene.hpp"
#include "scoring/simulation.hpp"

namespace mojito::scoring {

/// The sub-metrics of one proposal (before EP normalisation and aggregation); a metric not computed is 1.
struct ProposalMetrics {
  double nc = 1, dac = 1, ddc = 1, tlc = 1, ttc = 1, lk = 1, comfort = 1, hc = 1;
  double progress_raw = 0;
  int first_collision = -1, first_ttc = -1;
  /// The multiplicative metrics that mask progress in EP normalisation (v1: NC·DAC; v2: NC·DAC·DDC·TLC).
  double multiplier(Version v) const { return v == Version::V1 ? nc * dac : nc * dac * ddc * tlc; }
};

/// Scores of the agent proposal, with the official column values.
struct Result {
  Version version = Version::V1;
  double nc = 1, dac = 1, ddc = 1, tlc = 1, ep = 1, ttc = 1, lk = 1, hc = 1, comfort = 1;
  double multiplicative_prod = 1;
  double pdm_score = 0;  // v2: NAVSIM's pre-filter S14 column; v1: PDMS
  double score = 0;      // v1: PDMS; v2: post-filter S14 (the one-stage final score without EC)
  double progress_raw = 0, pdm_progress_raw = 0;
  int first_collision = -1, first_ttc = -1;
  // no-filter (raw) v2 sub-metrics and human values, for diagnostics
  ProposalMetrics raw, human;
  bool human_filtered = false;
  Trajectory states;  // simulated agent states (41 x 11)
};

/// The agent's Result from its metrics, those of the PDM-Closed reference (EP normaliser over the two
/// proposals [PDM-Closed, agent]) and, v2 on original scenes, those of the human (filter: every column
/// where the human scores exactly 0 is set to 1 for the agent, and the product recomputed; null: none).
/// v1: PDMS = NC·DAC·(5·EP + 5·TTC + 2·C)/12. v2: S14 = NC·DAC·DDC·TLC·(5·EP + 5·TTC + 2·LK + 2·HC)/14;
/// extended comfort joins later (python/mojito/scoring/metrics.py), across two frames.
Result aggregate(Version version, const ProposalMetrics& agent, const ProposalMetrics& reference,
                 const ProposalMetrics* human, Trajectory states);

}  // namespace mojito::scoring
