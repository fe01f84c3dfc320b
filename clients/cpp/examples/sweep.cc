// Trains the paper's sweeping skill (examples/paper-sweep) on an lfd-server
// and reproduces it around the three obstacles:
//
//   lfd_sweep [--server 127.0.0.1:50051] [--examples examples/paper-sweep] [--skill NAME]
//
// The server address also comes from $LFD_SERVER. Exit status: 0 when the
// plan passed its verification, 3 when it was planned but failed it, 1 on a
// bad argument or file, 2 when the server refused or could not be reached.
#include <cstdlib>
#include <iomanip>
#include <iostream>

#include "lfd/client.h"

int main(int argc, char** argv) {
  std::string server = std::getenv("LFD_SERVER") ? std::getenv("LFD_SERVER") : "127.0.0.1:50051";
  std::string examples = "examples/paper-sweep";
  std::string skill = "cpp-sweep-" + std::to_string(std::chrono::system_clock::now().time_since_epoch().count() % 1000000);
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    if ((a == "--server" || a == "--examples" || a == "--skill") && i + 1 < argc) {
      (a == "--server" ? server : a == "--examples" ? examples : skill) = argv[++i];
    } else {
      std::cerr << "usage: lfd_sweep [--server HOST:PORT] [--examples DIR] [--skill NAME]\n";
      return 1;
    }
  }
  try {
    lfd::Client c(server);
    c.create(skill, 2, "the paper's sweeping task (sec. 5), from C++");
    auto up = c.upload_csv(skill, {examples + "/demo-1.csv", examples + "/demo-2.csv",
                                   examples + "/demo-3.csv"});
    std::cout << "uploaded " << up.demonstrations_received() << " demonstrations, "
              << up.samples_received() << " samples\n";
    auto trained = c.train(skill, lfd::TrainOptions::fixed(6), [](const lfd::v1::TrainingProgress& p) {
      if (p.stage() != lfd::v1::TRAINING_STAGE_EM) {
        std::cerr << "  [" << std::setw(3) << int(p.fraction() * 100) << "%] " << p.message() << "\n";
      }
    });
    const auto& rep = trained.training_report();
    std::cout << "trained K=" << rep.components() << ", mean log-likelihood " << std::fixed
              << std::setprecision(3) << rep.mean_log_likelihood() << ", " << rep.iterations()
              << " EM iterations\n";
    lfd::ReproduceOptions o;
    o.obstacles = lfd::read_obstacles(examples + "/obstacles.json");
    auto r = c.reproduce(skill, o);
    const auto& v = r.verification();
    std::cout << (v.success() ? "success" : "FAILED") << ": " << r.trajectory_size()
              << " waypoints; min clearance " << v.min_clearance() * 1e3 << " mm; goal error "
              << std::setprecision(4) << v.goal_error() * 1e3 << " mm; rms deviation "
              << std::setprecision(3) << v.rms_deviation() * 1e3 << " mm; adjusted components";
    for (int k : v.adjusted_components()) std::cout << " " << k;
    std::cout << "\n";
    if (!v.success()) std::cout << "  reason: " << v.reason() << "\n";
    c.remove(skill);
    return v.success() ? 0 : 3;
  } catch (const lfd::Error& e) {
    std::cerr << "error: " << e.what() << "\n";
    const auto code = e.code();
    return code == grpc::UNAVAILABLE || code == grpc::DEADLINE_EXCEEDED || code == grpc::INTERNAL ||
                   code == grpc::UNKNOWN
               ? 2
               : 1;
  } catch (const std::exception& e) {
    std::cerr << "error: " << e.what() << "\n";
    return 1;
  }
}
