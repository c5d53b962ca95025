// ArrayEngine: the stepping (threads, shards and chunks of whole channels, time blocks, the
// sample loop).
// Configuration is in array_engine.cpp, the procedures in array_engine_procedures.cpp, the
// modulation in array_engine_modulation.cpp.
#include "core/engine/array_engine.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <exception>
#include <limits>
#include <stdexcept>
#include <string>
#include <thread>

#include "sim/units.hpp"

#include "core/engine/engine_stages.hpp"
#include "core/engine/sample_barrier.hpp"

namespace stmarray::engine {

std::vector<ArrayEngine::Shard> ArrayEngine::cut(const Shard& whole, Eigen::Index per,
                                                  int max_pieces) const {
  // Walk the channels of `whole`, closing a piece once it holds >= per tips (the last allowed
  // piece takes the rest; channels without tips join the piece before them). A cut is valid only
  // where the channels on each side hold contiguous, disjoint tip ranges; otherwise `whole`.
  if (max_pieces <= 1 || !bank_->supports_shards()) return {whole};
  const mux::ChannelTopology& topo = bank_->topology();
  std::vector<Shard> out;
  Eigen::Index c = whole.c0, t_next = whole.t0;
  while (c < whole.c1) {
    const bool last = static_cast<int>(out.size()) == max_pieces - 1;
    Shard piece{t_next, t_next, c, c};
    Eigen::Index lo = n_, hi = -1, count = 0;
    while (c < whole.c1 && (count < per || last)) {
      for (int k : topo.tips_on(c)) {
        lo = std::min<Eigen::Index>(lo, k);
        hi = std::max<Eigen::Index>(hi, k);
        ++count;
      }
      ++c;
    }
    if (count == 0) {
      if (out.empty()) return {whole};
      out.back().c1 = c;
      continue;
    }
    if (lo != t_next || hi - lo + 1 != count) return {whole};
    piece.t1 = hi + 1;
    piece.c1 = c;
    t_next = piece.t1;
    out.push_back(piece);
  }
  if (out.empty() || t_next != whole.t1) return {whole};
  return out;
}

std::vector<ArrayEngine::Shard> ArrayEngine::make_shards(int threads) const {
  // `threads` runs of whole channels with roughly equal tip counts.
  const Eigen::Index per = (n_ + threads - 1) / std::max(threads, 1);
  return cut(Shard{0, n_, 0, n_channels_}, per, threads);
}

std::vector<ArrayEngine::Shard> ArrayEngine::chunks_of(const Shard& shard, bool threaded) const {
  Eigen::Index want = config_.chunk_tips;
  if (threaded) want = std::min<Eigen::Index>(want, std::max<Eigen::Index>(32, (shard.t1 - shard.t0) / 4));
  return cut(shard, want, std::numeric_limits<int>::max());
}

bool ArrayEngine::time_blocks(bool sample_by_sample) const noexcept {
  return !sample_by_sample && bank_->supports_shards() && bank_->supports_time_blocks();
}

std::vector<ArrayEngine::Shard> ArrayEngine::run_shards(bool long_blocks) const {
  const int per =
      long_blocks ? config_.min_tips_per_thread : config_.min_tips_per_thread_sample_by_sample;
  const int by_size = static_cast<int>(std::max<Eigen::Index>(1, n_ / per));
  // No more threads than the machine runs at once: the threads meet every block (every sample
  // stepping sample by sample), and one waiting for a core there made 3 threads on 2 cores 22x
  // slower than 2. The results do not depend on the count.
  const int cores = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  return make_shards(std::min({threads_, by_size, cores}));
}

bool ArrayEngine::long_blocks(bool blocks, std::int64_t decimation) const noexcept {
  return blocks && std::min<std::int64_t>(decimation, config_.max_block_samples) >= kMinThreadedBlock;
}

int ArrayEngine::effective_threads(bool sample_by_sample, std::int64_t decimation) const {
  return static_cast<int>(run_shards(long_blocks(time_blocks(sample_by_sample), decimation)).size());
}

void ArrayEngine::step_shard(const Shard& sh, LateralTrajectory* trajectory,
                             std::int64_t ahead) noexcept {
  const Eigen::Index t0 = sh.t0, t1 = sh.t1, c0 = sh.c0, c1 = sh.c1;
  if (trajectory) trajectory->positions(sample_ + ahead, t0, t1, x_nm_, y_nm_);
  const int* ch = channel_of_.data();
  // Tips with a lock-in background need the tone's drive this sample (subtract_null, below).
  std::int64_t any_null = 0;
  for (Eigen::Index k = t0; k < t1; ++k) any_null |= null_on_[k];
  const stages::ToneRamp ramp{envelope_.data(), fade_V_.data(), fade_step_V_.data(), was_on_.data(), ramp_step_,
                              any_null != 0 ? drive_V_.data() : nullptr};
  if (mod_response_.empty())
    stages::command(u_.data(), modulation_on_.data(), modulation_V_.data(), osc_.sin().data(),
                    ramp, u_cmd_.data(), t0, t1);
  else
    stages::command_scaled(u_.data(), modulation_on_.data(), modulation_V_.data(),
                           osc_.sin().data(), mod_response_.data(), bank_->z_command_min_V(),
                           bank_->z_command_max_V(), ramp, u_cmd_.data(), t0, t1);

  if (bank_->supports_shards())
    bank_->step_shard(t0, t1, c0, c1, u_cmd_, x_nm_, y_nm_, channel_V_, ahead);
  else
    bank_->step(u_cmd_, x_nm_, y_nm_, channel_V_);  // one shard, one sample at a time

  notch_V_.segment(c0, c1 - c0) = channel_V_.segment(c0, c1 - c0);
  notch_.step(notch_V_, c0, c1);
  // Saturation of the raw ADC sample and ln|i| of the notch-filtered current, per channel
  // (every tip on a channel shares them); logs by sim::vlog (vectorises; the same bits in a
  // SIMD packet as in a scalar tail, so a tip's result does not depend on its shard).
  stages::channel_stage(channel_V_.data(), notch_V_.data(), inv_gain_V_per_A_.data(),
                        0.999 * bank_->adc_full_scale_V(), chan_sat_.data(),
                        ln_channel_A_.data(), c0, c1);
  stages::fan_out(channel_V_.data(), chan_sat_.data(), ch, lock_in_in_.data(),
                  channel_saturated_.data(), t0, t1);
  // Each lock-in reads its input less its background, where one was measured.
  if (any_null != 0)
    stages::subtract_null(lock_in_in_.data(), osc_.sin().data(), osc_.cos().data(), null_x_.data(), null_y_.data(),
                          drive_V_.data(), t0, t1);
  lock_in_.step(lock_in_in_, osc_.sin(), osc_.cos(), t0, t1);
  osc_.step(t0, t1);
  const double* lx = lock_in_.x().data();
  const double* ly = lock_in_.y().data();
  stages::logs(lx, ly, ln_channel_A_.data(), ln_gain_.data(), ch, ln_current_A_.data(), ln_didz_A_.data(), t0, t1);
  bank_->faults(bank_fault_, t0, t1);
  loops_.step(ln_current_A_, ln_didz_A_, channel_saturated_, bank_fault_, u_, modulation_on_,
              coarse_nm_, t0, t1, ahead);
  // An approach measuring its lock-in's background (rare: look in SIMD lanes first).
  const std::uint8_t* null_flag = loops_.null_flags().data();
  std::int64_t measuring = 0;
  for (Eigen::Index k = t0; k < t1; ++k) measuring |= null_flag[k];
  if (measuring != 0) measure_nulls(t0, t1);
  // Coarse steps are rare (approach only): look for one in SIMD lanes first.
  const double* coarse = coarse_nm_.data();
  std::int64_t any_coarse = 0;
  for (Eigen::Index k = t0; k < t1; ++k) any_coarse |= coarse[k] != 0.0 ? 1 : 0;
  if (any_coarse != 0) {
    for (Eigen::Index k = t0; k < t1; ++k) {
      if (coarse_nm_[k] != 0.0) bank_->coarse_step_nm(k, coarse_nm_[k]);
    }
  }

  // Block accumulators (the recorded quantities).
  const Eigen::Index m = t1 - t0;
  acc_u_.segment(t0, m) += u_.segment(t0, m);
  acc_e_.segment(t0, m) += loops_.error().segment(t0, m);
  stages::accumulate(notch_V_.data(), inv_gain_V_per_A_.data(), lx, ly, ch, acc_i_.data(), acc_a_.data(),
                     matched_dc_ ? nullptr : acc_dc_.data(), t0, t1);
  if (matched_dc_) {
    // Dedicated channels: channel index == tip index.
    for (Eigen::Index k = t0; k < t1; ++k) dc_tmp_[k] = std::abs(notch_V_[k]) * inv_gain_V_per_A_[k];
    dc_lpf_.step(dc_tmp_, t0, t1);
    acc_dc_.segment(t0, m) += dc_tmp_.segment(t0, m);
  }
}

void ArrayEngine::step_block(const std::vector<Shard>& chunks, LateralTrajectory* trajectory,
                             std::int64_t samples) noexcept {
  for (const Shard& c : chunks)
    for (std::int64_t j = 0; j < samples; ++j) step_shard(c, trajectory, j);
}

void ArrayEngine::commit_samples(std::int64_t samples) noexcept {
  if (bank_->supports_shards()) bank_->commit_samples(samples);
  loops_.advance(samples);
  sample_ += samples;
}

RunResult ArrayEngine::run(std::int64_t samples, const RunControl& control) {
  if (samples < 0) throw std::invalid_argument("run: samples must be >= 0");
  if (control.decimation < 1) throw std::invalid_argument("run: decimation must be >= 1");
  if (in_run_.exchange(true, std::memory_order_acq_rel))
    throw std::logic_error("ArrayEngine::run: a run is already in progress on this engine (in another "
                           "thread, or this call comes from its own observer or progress callback); "
                           "one run at a time");
  // The run's thread owns the engine and its bank until the run ends, however it ends.
  struct RunState {
    ArrayEngine& e;
    explicit RunState(ArrayEngine& engine) : e(engine) {
      e.run_thread_.store(std::this_thread::get_id(), std::memory_order_release);
      e.bank_->set_run_thread(std::this_thread::get_id());
    }
    ~RunState() {
      e.bank_->set_run_thread(std::thread::id{});
      e.run_thread_.store(std::thread::id{}, std::memory_order_release);
      e.in_run_.store(false, std::memory_order_release);
    }
  } run_state(*this);
  RunResult result;
  std::int64_t progress_every = std::max<std::int64_t>(control.decimation, samples / 20);
  if (control.progress_every > 0) progress_every = std::min(progress_every, control.progress_every);
  std::int64_t in_block = 0;
  acc_u_.setZero(); acc_i_.setZero(); acc_a_.setZero(); acc_e_.setZero(); acc_dc_.setZero();
  // Time blocks need a bank whose tips read nothing of other chunks; otherwise (and when asked
  // to) every tip steps one sample at a time.
  const bool blocks = time_blocks(control.sample_by_sample);
  // Blocks shorter than kMinThreadedBlock hand off nearly every sample: thread as if sample by
  // sample.
  const std::vector<Shard> shards = run_shards(long_blocks(blocks, control.decimation));
  const int n_workers = static_cast<int>(shards.size()) - 1;
  const std::int64_t max_block = blocks ? config_.max_block_samples : 1;
  std::vector<std::vector<Shard>> chunks;
  for (const Shard& sh : shards)
    chunks.push_back(blocks ? chunks_of(sh, n_workers > 0) : std::vector<Shard>{sh});

  // The run advances in blocks of samples that never cross a recorded block's end, a progress
  // report or the end of the run; everything between blocks (commit, recording, observer,
  // progress, cancel) happens on the calling thread.
  std::int64_t done = 0, next_progress = progress_every;
  auto block_length = [&]() -> std::int64_t {
    std::int64_t b = std::min(control.decimation - in_block, samples - done);
    if (control.progress) b = std::min(b, next_progress - done);
    return std::max<std::int64_t>(1, std::min(b, max_block));
  };
  // Returns true when the run should stop after this block.
  auto between_blocks = [&](std::int64_t b) -> bool {
    commit_samples(b);
    done += b;
    in_block += b;
    bool stop = false;
    if (in_block == control.decimation) {
      const double inv = 1.0 / static_cast<double>(in_block);
      blk_u_ = acc_u_ * inv; blk_i_ = acc_i_ * inv; blk_a_ = acc_a_ * inv; blk_e_ = acc_e_ * inv;
      blk_dc_ = acc_dc_ * inv;
      acc_u_.setZero(); acc_i_.setZero(); acc_a_.setZero(); acc_e_.setZero(); acc_dc_.setZero();
      in_block = 0;
      if (control.observer) control.observer->on_block(*this, sample_);
      if (control.cancel && control.cancel->load(std::memory_order_relaxed)) {
        result.cancelled = true;
        stop = true;
      }
      if (control.until_idle && !stop) {
        bool busy = false;
        for (Eigen::Index k = 0; k < n_ && !busy; ++k) busy = loops_.busy(k);
        if (!busy) {
          result.idle = true;
          stop = true;
        }
      }
    }
    const bool last = stop || done >= samples;
    if (control.progress && (done >= next_progress || last)) {
      control.progress(static_cast<double>(done) / static_cast<double>(samples));
      while (next_progress <= done) next_progress += progress_every;
    }
    // The observer and the progress callback may have set a bias on the bank.
    if (!last && (control.progress || control.observer)) enforce_bias_interlock();
    return last;
  };

  if (samples == 0) return result;
  if (control.observer) control.observer->on_run_start(*this);
  enforce_bias_interlock();
  std::int64_t b = block_length();
  if (n_workers == 0) {
    for (;;) {
      step_block(chunks[0], control.trajectory, b);
      if (between_blocks(b)) break;
      b = block_length();
    }
  } else {
    SampleBarrier barrier(n_workers);
    std::atomic<bool> stop{false};
    // Written by the calling thread between blocks, before the barrier releases the workers.
    std::int64_t shared_b = b;
    std::vector<std::thread> workers;
    workers.reserve(static_cast<std::size_t>(n_workers));
    for (int w = 1; w <= n_workers; ++w) {
      workers.emplace_back([&, w] {
        for (;;) {
          step_block(chunks[static_cast<std::size_t>(w)], control.trajectory, shared_b);
          barrier.worker_arrive_and_wait();
          if (stop.load(std::memory_order_acquire)) break;
        }
      });
    }
    // The observer and the progress callback may throw (the run then ends there, its samples
    // committed): release and join the workers before the exception leaves.
    std::exception_ptr failure;
    for (;;) {
      step_block(chunks[0], control.trajectory, b);
      barrier.master_wait_all();
      bool last = true;
      try {
        last = between_blocks(b);
      } catch (...) {
        failure = std::current_exception();
        last = true;
      }
      if (last) {
        stop.store(true, std::memory_order_release);
      } else {
        b = block_length();
        shared_b = b;
      }
      barrier.master_release();
      if (last) break;
    }
    for (auto& t : workers) t.join();
    if (failure) std::rethrow_exception(failure);
  }
  result.samples = done;
  return result;
}

RunResult ArrayEngine::run_seconds(double seconds, const RunControl& control) {
  if (!(seconds >= 0.0) || !std::isfinite(seconds))
    throw std::invalid_argument("run: seconds must be finite and >= 0, got " + num_text(seconds));
  return run(static_cast<std::int64_t>(std::llround(seconds * fs_)), control);
}

}  // namespace stmarray::engine
