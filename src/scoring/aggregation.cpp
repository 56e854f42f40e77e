#include "scoring/aggregation.hpp"

#include <algorithm>
#include <utility>

namespace mojito::scoring {
namespace {

constexpr double kProgressThreshold = 5.0;  // m: below it, every proposal's EP is 1 (v1: unless masked)

/// S14 of v2 from a Result's columns.
double s14(const Result& x) {
  return x.multiplicative_prod * ((x.ep * 5.0 + x.ttc * 5.0 + x.lk * 2.0 + x.hc * 2.0) / 14.0);
}

}  // namespace

Result aggregate(Version version, const ProposalMetrics& a, const ProposalMetrics& reference,
                 const ProposalMetrics* human, Trajectory states) {
  Result r;
  r.version = version;
  r.states = std::move(states);
  r.raw = a;
  r.progress_raw = a.progress_raw;
  r.pdm_progress_raw = reference.progress_raw;
  r.first_collision = a.first_collision;
  r.first_ttc = a.first_ttc;

  // EP normalisation over the two proposals [PDM-Closed, agent]
  const double mult_a = a.multiplier(version), mult_p = reference.multiplier(version);
  const double masked_a = a.progress_raw * mult_a, masked_p = reference.progress_raw * mult_p;
  const double best = std::max(masked_p, masked_a);
  if (version == Version::V1) {
    r.ep = best > kProgressThreshold ? masked_a / best : (mult_a == 0.0 ? 0.0 : 1.0);
  } else {
    r.ep = best > kProgressThreshold ? std::clamp(a.progress_raw / best, 0.0, 1.0) : 1.0;
  }

  r.nc = a.nc, r.dac = a.dac, r.ddc = a.ddc, r.tlc = a.tlc, r.ttc = a.ttc, r.lk = a.lk, r.hc = a.hc;
  r.comfort = a.comfort;
  if (version == Version::V1) {
    r.multiplicative_prod = r.nc * r.dac;
    r.score = r.multiplicative_prod * ((r.ep * 5.0 + r.ttc * 5.0 + r.comfort * 2.0) / 12.0);
    r.pdm_score = r.score;
    return r;
  }
  r.multiplicative_prod = r.nc * r.dac * r.ddc * r.tlc;
  r.pdm_score = s14(r);
  if (human) {
    const ProposalMetrics& h = *human;
    r.human = h;
    auto filt = [&](double human_value, double& agent) {
      if (human_value == 0.0 && agent != 1.0) {
        agent = 1.0;
        r.human_filtered = true;
      }
    };
    filt(h.nc, r.nc);
    filt(h.dac, r.dac);
    filt(h.ddc, r.ddc);
    filt(h.tlc, r.tlc);
    filt(h.ttc, r.ttc);
    filt(h.lk, r.lk);
    r.multiplicative_prod = r.nc * r.dac * r.ddc * r.tlc;
  }
  r.score = s14(r);
  return r;
}

}  // namespace mojito::scoring
