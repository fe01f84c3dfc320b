// lfd C++ client: the verbs of the lfd.v1 skill service over gRPC.
//
//   lfd::Client c("127.0.0.1:50051");
//   c.create("sweep", 2);
//   c.upload_csv("sweep", {"demo-1.csv", "demo-2.csv", "demo-3.csv"});
//   c.train("sweep", lfd::TrainOptions::fixed(6),
//           [](const lfd::v1::TrainingProgress& p) { std::cerr << p.message() << "\n"; });
//   lfd::ReproduceOptions o;
//   o.obstacles = lfd::read_obstacles("obstacles.json");
//   auto r = c.reproduce("sweep", o);
//   r.verification().success();
//
// Units: metres, seconds, radians. Every call throws lfd::Error (carrying the
// gRPC status code and the server's message) when the server refuses it;
// reading files throws std::runtime_error naming the file and line.
#pragma once

#include <chrono>
#include <functional>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include <grpcpp/grpcpp.h>

#include "lfd/v1/skill_service.grpc.pb.h"
#include "lfd/v1/skill_service.pb.h"

namespace lfd {

namespace v1 = ::lfd::v1;

// A failed RPC: the status code (NOT_FOUND, INVALID_ARGUMENT, UNAVAILABLE, ...)
// and the server's message, which says what to change.
class Error : public std::runtime_error {
 public:
  Error(const std::string& what_rpc, const grpc::Status& status);
  grpc::StatusCode code() const { return code_; }
  const std::string& message() const { return message_; }

 private:
  grpc::StatusCode code_;
  std::string message_;
};

// One demonstration: time-stamped samples in task space (x, y[, z], metres)
// or joint space (radians, in joint_names order).
struct Demonstration {
  std::string id;
  v1::SampleSpace space = v1::SAMPLE_SPACE_TASK;
  std::vector<std::string> joint_names;  // joint space only
  std::vector<double> t;                 // seconds from the start, increasing
  std::vector<std::vector<double>> values;
};

// Reads one demonstration CSV: a header row `t,x,y`, `t,x,y,z` or
// `t,right_j0,...,right_j6` (columns matched by name, any order), then one
// sample per row. The id is the file's stem. Throws std::runtime_error.
Demonstration read_csv(const std::string& path);

// Reads an obstacles file `{"obstacles": [...]}` in the scenario format
// (sphere, box, capsule; see docs/scenario.md). Convex hulls, whose points
// the scenario format nests, are built in code instead. Throws
// std::runtime_error naming the file and the problem.
std::vector<v1::Obstacle> read_obstacles(const std::string& path);

// How training chooses the number of components K.
struct TrainOptions {
  int fixed_components = 0;          // > 0: this K
  v1::Criterion criterion = v1::CRITERION_BIC;
  int max_components = 0;            // criterion over 1..max (0 = server default 10)
  uint64_t seed = 0;
  static TrainOptions fixed(int k) {
    TrainOptions o;
    o.fixed_components = k;
    return o;
  }
  static TrainOptions select(v1::Criterion c, int max_k) {
    TrainOptions o;
    o.criterion = c;
    o.max_components = max_k;
    return o;
  }
};

// Options of a reproduction; unset fields take the server's defaults.
struct ReproduceOptions {
  std::vector<double> start, goal;   // empty: the demonstrations' mean start / goal
  std::vector<v1::Obstacle> obstacles;
  int steps = 0;                     // 0: 200 waypoints
  std::optional<double> tool_radius; // unset: 0.004 m; 0 is a point tool
  std::optional<double> margin;      // unset: 0.001 m; 0 allows touching
  v1::PlanningMethod method = v1::PLANNING_METHOD_ADAPTIVE;
};

// Called for each streamed training progress event.
using ProgressFn = std::function<void(const v1::TrainingProgress&)>;

class Client {
 public:
  // `address` is host:port; an http:// prefix is accepted. Every call has a
  // deadline of `timeout`.
  explicit Client(const std::string& address,
                  std::chrono::milliseconds timeout = std::chrono::seconds(60));

  v1::Skill create(const std::string& name, int dimension, const std::string& description = "");
  v1::Skill get(const std::string& name, uint64_t revision = 0);
  std::vector<v1::Skill> list();
  void remove(const std::string& name);

  // One atomic client stream, chunked to stay far below the message limit.
  v1::UploadDemonstrationsResponse upload(const std::string& name,
                                          const std::vector<Demonstration>& demos,
                                          bool replace = false);
  v1::UploadDemonstrationsResponse upload_csv(const std::string& name,
                                              const std::vector<std::string>& paths,
                                              bool replace = false);

  // Trains and returns the trained skill; `on_progress` sees every event.
  v1::Skill train(const std::string& name, const TrainOptions& options,
                  const ProgressFn& on_progress = {});

  // Plans a verified reproduction. A plan that fails its own verification is
  // returned, not thrown: check response.verification().success() and reason().
  v1::ReproduceResponse reproduce(const std::string& name, const ReproduceOptions& options = {});

  // The generated stub, for everything else (revisions, aliases, ...).
  v1::SkillService::Stub& stub() { return *stub_; }

 private:
  void deadline(grpc::ClientContext& ctx) const;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::SkillService::Stub> stub_;
  std::chrono::milliseconds timeout_;
};

// `skills/{name}` unless it already is a resource name.
std::string resource_name(const std::string& name);

}  // namespace lfd
