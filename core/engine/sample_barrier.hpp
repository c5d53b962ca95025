#pragma once
// Master/worker barrier for the threaded engine, once per time block (once per sample when the
// engine steps sample by sample): workers arrive and spin; the master waits for all of them,
// runs the commit (and any recording, observer and progress work) alone on the calling thread,
// then releases the next block. Spinning on plain loads keeps the hand-off
// short; after a while it falls back to PAUSE and then to yield, so an oversubscribed machine
// degrades instead of stalling.

#include <atomic>
#include <cstdint>
#include <thread>

namespace stmarray::engine {

class SampleBarrier {
 public:
  explicit SampleBarrier(int workers) : workers_(workers) {}
  void worker_arrive_and_wait() noexcept {
    const std::uint64_t gen = generation_.load(std::memory_order_acquire);
    arrived_.fetch_add(1, std::memory_order_acq_rel);
    spin_until([&] { return generation_.load(std::memory_order_acquire) != gen; });
  }
  void master_wait_all() noexcept {
    spin_until([&] { return arrived_.load(std::memory_order_acquire) == workers_; });
  }
  void master_release() noexcept {
    arrived_.store(0, std::memory_order_relaxed);
    generation_.fetch_add(1, std::memory_order_acq_rel);
  }

 private:
  template <typename F>
  static void spin_until(F done) noexcept {
    for (int i = 0; !done(); ++i) {
      if (i < 20000) continue;
      if (i < 24000) {
#if defined(__x86_64__) || defined(__i386__)
        __builtin_ia32_pause();
#endif
      } else {
        std::this_thread::yield();
      }
    }
  }
  const int workers_;
  alignas(64) std::atomic<int> arrived_{0};
  alignas(64) std::atomic<std::uint64_t> generation_{0};
};

}  // namespace stmarray::engine
