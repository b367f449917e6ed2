// A small pool of worker threads kept by a World: parallel loops over per-item slots.
#pragma once
#include <atomic>
#include <condition_variable>
#include <cstddef>
#include <exception>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace grainbreak {

// Threads to use for a requested count: 0 means the hardware's (std::thread::hardware_concurrency,
// 1 where it is unknown); InputError naming `what` for a count < 0 or > max_threads.
constexpr int max_threads = 256;
int resolve_threads(int requested, const char* what);

// Workers are started once (resize) and wait between loops, so a loop costs a wake-up, not a
// thread creation. A loop hands out blocks of items in whatever order the threads take them: a
// caller whose items write only their own slots gets the same result for every thread count
// (docs/design.md, Threads). With 1 thread no worker exists and loops run on the caller.
// A pool carried into a child by fork() runs its loops on the caller (its workers are not there).
class ThreadPool {
 public:
  ThreadPool() = default;
  ~ThreadPool();
  ThreadPool(const ThreadPool&) = delete;
  ThreadPool& operator=(const ThreadPool&) = delete;

  // Threads that run a loop, the caller included (>= 1).
  void resize(int threads);
  int threads() const { return int(workers_.size()) + 1; }

  // Calls body(begin, end) on consecutive blocks [begin, end) of [0, n) of `block` items (the last
  // may be shorter), spread over the threads; returns when every block is done. An exception
  // thrown by a block is rethrown here (the first one caught; the other blocks still run).
  void parallel_for(std::size_t n, std::size_t block, const std::function<void(std::size_t, std::size_t)>& body);

 private:
  void stop();
  void work(unsigned long seen);  // a worker's loop; seen: the last loop started before it was
  void take_blocks();  // runs blocks of the current loop until none is left

  std::vector<std::thread> workers_;
  long owner_ = 0;  // process id that started the workers
  std::mutex mutex_;
  std::condition_variable wake_, done_;
  unsigned long generation_ = 0;  // loops started (workers wait for the next one)
  int running_ = 0;               // workers still in the current loop
  bool stopping_ = false;
  const std::function<void(std::size_t, std::size_t)>* body_ = nullptr;
  std::size_t n_ = 0, block_ = 1;
  std::atomic<std::size_t> next_{0};
  std::exception_ptr error_;
};

}  // namespace grainbreak
