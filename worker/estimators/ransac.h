// A generic RANSAC over a small estimator concept (STYLE.md #2, after COLMAP's optim/ransac.h).
//
// An estimator is a class with
//   using X_t = ...;                      // one datum of the first set (e.g. a source point)
//   using Y_t = ...;                      // its counterpart (e.g. the target point)
//   using M_t = ...;                      // the model (e.g. a Rigid3d)
//   static constexpr int kMinNumSamples;  // the minimal sample size
//   // All models consistent with the sample (empty for a degenerate sample). Must also accept more
//   // than kMinNumSamples data and then return the least-squares fit.
//   static std::vector<M_t> Estimate(const std::vector<X_t>&, const std::vector<Y_t>&);
//   // One non-negative residual per datum, in the units RansacOptions::max_error is given in.
//   static void Residuals(const std::vector<X_t>&, const std::vector<Y_t>&, const M_t&,
//                         std::vector<double>* residuals);
//
// RANSAC<Estimator> draws random samples without replacement (sample_size data, kMinNumSamples by
// default; the paper's Algorithms 2 and 3 use 5), fits the models, counts the data with
// residual < max_error, keeps the model with most inliers (ties: the smaller sum of inlier
// residuals), and stops after the number of trials that reaches `confidence` of having drawn one
// all-inlier sample, N = log(1 - confidence) / log(1 - w^s) for the inlier ratio w of the best
// model so far, clamped to [min_num_trials, max_num_trials]. The report's model is the best
// sample's model; callers refit on the inliers (eq. 17) with Estimator::Estimate on them.
// Runs repeat exactly for a given random_seed. Not thread-safe per instance; instances are cheap.
#pragma once

#include <algorithm>
#include <cmath>
#include <concepts>
#include <cstdint>
#include <limits>
#include <numeric>
#include <random>
#include <string>
#include <utility>
#include <vector>

namespace rgbd {

struct RansacOptions {
  // Inlier test: residual < max_error, in the units of the estimator's Residuals(). Must be > 0.
  double max_error = 0.0;
  // Probability of drawing at least one all-inlier sample before stopping, in (0, 1).
  double confidence = 0.999;
  // Bounds on the number of samples drawn; min <= max, max >= 1.
  int min_num_trials = 0;
  int max_num_trials = 2000;
  // Data per sample; 0 means Estimator::kMinNumSamples. Must be >= kMinNumSamples otherwise.
  int sample_size = 0;
  // Seed of the sampler (std::mt19937_64), so runs repeat.
  uint64_t random_seed = 0;

  // True when every field is in range; otherwise false and a reason in *why (when not null).
  bool Check(std::string* why) const;
};

template <typename Estimator>
concept RansacEstimator =
    requires(const std::vector<typename Estimator::X_t>& x, const std::vector<typename Estimator::Y_t>& y,
             const typename Estimator::M_t& model, std::vector<double>* residuals) {
      { Estimator::kMinNumSamples } -> std::convertible_to<int>;
      { Estimator::Estimate(x, y) } -> std::same_as<std::vector<typename Estimator::M_t>>;
      { Estimator::Residuals(x, y, model, residuals) };
    };

template <typename Model>
struct RansacReport {
  bool success = false;          // a model with at least sample_size inliers was found
  int num_trials = 0;            // samples drawn
  int num_inliers = 0;           // inliers of `model`
  std::vector<bool> inlier_mask; // per datum, residual < max_error under `model`
  Model model{};                 // the best sample's model (not refitted on the inliers)
};

// Number of trials for `confidence` given `num_inliers` of `num_data` and samples of `sample_size`.
int RansacRequiredTrials(int num_inliers, int num_data, int sample_size, double confidence);

template <RansacEstimator Estimator>
class RANSAC {
 public:
  using X_t = typename Estimator::X_t;
  using Y_t = typename Estimator::Y_t;
  using M_t = typename Estimator::M_t;
  using Report = RansacReport<M_t>;

  // `options` must pass Check() (CHECK-style precondition: an invalid options struct is a
  // programmer error; callers validate user input before).
  explicit RANSAC(const RansacOptions& options) : options_(options) {}

  // Runs RANSAC on the corresponding data x[i] <-> y[i] (x.size() == y.size()). Fewer data than
  // the sample size give a report with success == false and no trial.
  Report Estimate(const std::vector<X_t>& x, const std::vector<Y_t>& y) const {
    Report report;
    const int num_data = static_cast<int>(std::min(x.size(), y.size()));
    const int sample_size = options_.sample_size > 0 ? options_.sample_size : Estimator::kMinNumSamples;
    report.inlier_mask.assign(num_data, false);
    if (num_data < sample_size || sample_size < Estimator::kMinNumSamples) return report;

    std::mt19937_64 rng(options_.random_seed);
    std::vector<int> indices(num_data);
    std::iota(indices.begin(), indices.end(), 0);
    std::vector<X_t> sample_x(sample_size);
    std::vector<Y_t> sample_y(sample_size);
    std::vector<double> residuals;

    int best_inliers = -1;
    double best_cost = std::numeric_limits<double>::infinity();
    int required_trials = options_.max_num_trials;
    int trial = 0;
    for (; trial < options_.max_num_trials; ++trial) {
      if (trial >= options_.min_num_trials && trial >= required_trials) break;
      // Partial Fisher-Yates: the first sample_size entries become a uniform random sample.
      for (int k = 0; k < sample_size; ++k) {
        std::uniform_int_distribution<int> pick(k, num_data - 1);
        std::swap(indices[k], indices[pick(rng)]);
        sample_x[k] = x[indices[k]];
        sample_y[k] = y[indices[k]];
      }
      for (const M_t& model : Estimator::Estimate(sample_x, sample_y)) {
        Estimator::Residuals(x, y, model, &residuals);
        int inliers = 0;
        double cost = 0.0;
        for (int i = 0; i < num_data; ++i) {
          if (residuals[i] < options_.max_error) {
            ++inliers;
            cost += residuals[i];
          }
        }
        if (inliers > best_inliers || (inliers == best_inliers && cost < best_cost)) {
          best_inliers = inliers;
          best_cost = cost;
          report.model = model;
          required_trials = RansacRequiredTrials(inliers, num_data, sample_size, options_.confidence);
        }
      }
    }
    report.num_trials = trial;
    if (best_inliers < 0) return report;
    Estimator::Residuals(x, y, report.model, &residuals);
    report.num_inliers = 0;
    for (int i = 0; i < num_data; ++i) {
      report.inlier_mask[i] = residuals[i] < options_.max_error;
      report.num_inliers += report.inlier_mask[i] ? 1 : 0;
    }
    report.success = report.num_inliers >= sample_size;
    return report;
  }

 private:
  RansacOptions options_;
};

}  // namespace rgbd
