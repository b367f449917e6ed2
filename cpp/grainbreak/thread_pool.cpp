// Worker threads waiting on a condition variable; a loop's blocks taken from an atomic counter.
#include "grainbreak/thread_pool.hpp"

#include <string>

#include "grainbreak/types.hpp"

#if defined(__unix__) || defined(__APPLE__)
#include <unistd.h>
#define GRAINBREAK_PROCESS_ID() long(::getpid())
#else
#define GRAINBREAK_PROCESS_ID() 0L
#endif

namespace grainbreak {

int resolve_threads(int requested, const char* what) {
  if (requested < 0 || requested > max_threads)
    throw InputError(std::string(what) + ": threads must be 0 (the hardware's) or 1.." + std::to_string(max_threads) +
                     ", got " + std::to_string(requested));
  if (requested > 0) return requested;
  const unsigned hardware = std::thread::hardware_concurrency();
  return hardware == 0 ? 1 : int(std::min<unsigned>(hardware, max_threads));
}

ThreadPool::~ThreadPool() { stop(); }

void ThreadPool::stop() {
  if (workers_.empty()) return;
  if (GRAINBREAK_PROCESS_ID() != owner_) {
    // A forked child: the workers live in the parent only; their handles are dropped unjoined.
    new std::vector<std::thread>(std::move(workers_));  // deliberately leaked (no thread to join)
    workers_.clear();
    return;
  }
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stopping_ = true;
  }
  wake_.notify_all();
  for (std::thread& t : workers_) t.join();
  workers_.clear();
  stopping_ = false;
}

void ThreadPool::resize(int threads) {
  if (threads < 1 || threads > max_threads)
    throw InputError("ThreadPool: threads must be 1.." + std::to_string(max_threads) + ", got " + std::to_string(threads));
  if (threads == this->threads() && GRAINBREAK_PROCESS_ID() == owner_) return;
  stop();
  owner_ = GRAINBREAK_PROCESS_ID();
  // A new worker waits for the loop after the last one started: with `seen` at 0 while
  // generation_ > 0 it would run a loop that is over, or one loop twice, and its extra
  // decrement of running_ could let the caller return while another worker still ran a block.
  const unsigned long started = generation_;
  for (int k = 1; k < threads; ++k) workers_.emplace_back([this, started] { work(started); });
}

void ThreadPool::take_blocks() {
  for (;;) {
    const std::size_t begin = next_.fetch_add(block_);
    if (begin >= n_) return;
    try {
      (*body_)(begin, std::min(n_, begin + block_));
    } catch (...) {
      std::lock_guard<std::mutex> lock(mutex_);
      if (!error_) error_ = std::current_exception();
    }
  }
}

void ThreadPool::work(unsigned long seen) {
  for (;;) {
    {
      std::unique_lock<std::mutex> lock(mutex_);
      wake_.wait(lock, [&] { return stopping_ || generation_ != seen; });
      if (stopping_) return;
      seen = generation_;
    }
    take_blocks();
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (--running_ == 0) done_.notify_one();
    }
  }
}

void ThreadPool::parallel_for(std::size_t n, std::size_t block,
                              const std::function<void(std::size_t, std::size_t)>& body) {
  if (n == 0) return;
  block = std::max<std::size_t>(block, 1);
  // One block, no worker, or a forked child: the caller runs the loop.
  if (workers_.empty() || n <= block || GRAINBREAK_PROCESS_ID() != owner_) {
    for (std::size_t begin = 0; begin < n; begin += block) body(begin, std::min(n, begin + block));
    return;
  }
  {
    std::lock_guard<std::mutex> lock(mutex_);
    body_ = &body;
    n_ = n;
    block_ = block;
    next_.store(0);
    error_ = nullptr;
    running_ = int(workers_.size());
    ++generation_;
  }
  wake_.notify_all();
  take_blocks();
  std::exception_ptr error;
  {
    std::unique_lock<std::mutex> lock(mutex_);
    done_.wait(lock, [&] { return running_ == 0; });
    body_ = nullptr;
    error = error_;
    error_ = nullptr;
  }
  if (error) std::rethrow_exception(error);
}

}  // namespace grainbreak
