// The server's connection queue: a fixed pool of workers and a bounded
// backlog. cpp-httplib hands each accepted connection to a task queue; its
// own pool queues without limit. Here a connection past the backlog goes to
// one "shed" worker that answers 503 at once (InShedLane() tells the
// handler), and past the shed lane's own bound the acceptor waits: memory
// and threads stay bounded however many clients connect.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

namespace mocapdb::server {

struct QueueStats {
  std::atomic<std::int64_t> queued{0};   // waiting for a worker
  std::atomic<std::int64_t> running{0};  // being served
  std::atomic<std::int64_t> shed{0};     // answered 503 by the shed lane
};

class BoundedTaskQueue {
 public:
  BoundedTaskQueue(int workers, int capacity, int shed_capacity,
                   std::shared_ptr<QueueStats> stats);
  ~BoundedTaskQueue();
  BoundedTaskQueue(const BoundedTaskQueue&) = delete;
  BoundedTaskQueue& operator=(const BoundedTaskQueue&) = delete;

  // Runs fn on a worker; past the backlog, on the shed lane; past that,
  // blocks until there is room.
  void Enqueue(std::function<void()> fn);
  // Lets the queued tasks finish, then joins every thread.
  void Shutdown();

  // True on the shed lane's thread: the task should refuse its work.
  static bool InShedLane();

  // Runs fn once on each worker thread (ahead of queued connections): each
  // takes one copy and waits for the others to start, so no worker runs two.
  // Returns how many ran within timeout_s; the rest run when their worker
  // is free (fn must own what it uses).
  int RunOnEveryWorker(std::function<void()> fn, double timeout_s);

 private:
  void Work(bool shed_lane);

  const std::size_t capacity_, shed_capacity_;
  std::shared_ptr<QueueStats> stats_;
  std::mutex mu_;
  std::condition_variable work_cv_, shed_cv_, room_cv_;
  std::deque<std::function<void()>> tasks_, shed_tasks_;
  bool stopping_ = false;
  int workers_ = 0;
  std::vector<std::thread> threads_;
};

}  // namespace mocapdb::server
