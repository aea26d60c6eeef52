#include "query/server/task_queue.h"

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <memory>

namespace mocapdb::server {
namespace {
thread_local bool t_shed_lane = false;
}

BoundedTaskQueue::BoundedTaskQueue(int workers, int capacity, int shed_capacity,
                                   std::shared_ptr<QueueStats> stats)
    : capacity_(static_cast<std::size_t>(std::max(capacity, 1))),
      shed_capacity_(static_cast<std::size_t>(std::max(shed_capacity, 1))),
      stats_(stats ? std::move(stats) : std::make_shared<QueueStats>()) {
  workers_ = std::max(workers, 1);
  for (int i = 0; i < workers_; ++i)
    threads_.emplace_back([this] { Work(false); });
  threads_.emplace_back([this] { Work(true); });
}

BoundedTaskQueue::~BoundedTaskQueue() { Shutdown(); }

bool BoundedTaskQueue::InShedLane() { return t_shed_lane; }

void BoundedTaskQueue::Enqueue(std::function<void()> fn) {
  std::unique_lock<std::mutex> lock(mu_);
  room_cv_.wait(lock, [&] {
    return stopping_ || tasks_.size() < capacity_ ||
           shed_tasks_.size() < shed_capacity_;
  });
  if (stopping_) {
    // Shutting down: serve it here, so that its socket is closed.
    lock.unlock();
    fn();
    return;
  }
  if (tasks_.size() < capacity_) {
    tasks_.push_back(std::move(fn));
    ++stats_->queued;
    work_cv_.notify_one();
  } else {
    shed_tasks_.push_back(std::move(fn));
    ++stats_->shed;
    shed_cv_.notify_one();
  }
}

void BoundedTaskQueue::Work(bool shed_lane) {
  t_shed_lane = shed_lane;
  auto& queue = shed_lane ? shed_tasks_ : tasks_;
  auto& cv = shed_lane ? shed_cv_ : work_cv_;
  for (;;) {
    std::function<void()> fn;
    {
      std::unique_lock<std::mutex> lock(mu_);
      cv.wait(lock, [&] { return stopping_ || !queue.empty(); });
      if (queue.empty()) return;  // stopping, and nothing left
      fn = std::move(queue.front());
      queue.pop_front();
      if (!shed_lane) --stats_->queued;
      room_cv_.notify_one();
    }
    if (!shed_lane) ++stats_->running;
    fn();
    if (!shed_lane) --stats_->running;
  }
}

int BoundedTaskQueue::RunOnEveryWorker(std::function<void()> fn,
                                       double timeout_s) {
  struct Round {
    std::mutex mu;
    std::condition_variable cv;
    int started = 0, done = 0;
  };
  auto round = std::make_shared<Round>();
  const int n = workers_;
  const auto deadline =
      std::chrono::steady_clock::now() +
      std::chrono::duration_cast<std::chrono::steady_clock::duration>(
          std::chrono::duration<double>(timeout_s));
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (stopping_) return 0;
    for (int i = 0; i < n; ++i) {
      tasks_.push_front([round, fn, n, deadline] {
        std::unique_lock<std::mutex> lock(round->mu);
        ++round->started;
        round->cv.notify_all();
        round->cv.wait_until(lock, deadline,
                             [&] { return round->started >= n; });
        lock.unlock();
        fn();
        lock.lock();
        ++round->done;
        round->cv.notify_all();
      });
      ++stats_->queued;
    }
  }
  work_cv_.notify_all();
  std::unique_lock<std::mutex> lock(round->mu);
  round->cv.wait_until(lock, deadline, [&] { return round->done >= n; });
  return round->done;
}

void BoundedTaskQueue::Shutdown() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (stopping_ && threads_.empty()) return;
    stopping_ = true;
  }
  work_cv_.notify_all();
  shed_cv_.notify_all();
  room_cv_.notify_all();
  for (std::thread& t : threads_) {
    if (t.joinable()) t.join();
  }
  threads_.clear();
}

}  // namespace mocapdb::server
