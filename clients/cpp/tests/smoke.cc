// Smoke test of the C++ client against a real lfd-server at $LFD_SERVER:
// create, upload CSV, train with progress, reproduce with obstacles (and a
// point tool), the errors a user meets, delete. Prints one line per check and
// "N passed, N failed"; exits non-zero if any check failed.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>

#include "lfd/client.h"

namespace {

int passed = 0, failed = 0;

void expect(bool ok, const std::string& what) {
  (ok ? passed : failed)++;
  std::cout << (ok ? "ok   " : "FAIL ") << what << "\n";
}

template <typename F>
void expect_code(grpc::StatusCode want, const std::string& what, F&& f) {
  try {
    f();
    expect(false, what + " (no error)");
  } catch (const lfd::Error& e) {
    expect(e.code() == want, what + " -> " + e.what());
  }
}

}  // namespace

int main(int argc, char** argv) {
  const char* env = std::getenv("LFD_SERVER");
  if (!env || argc < 2) {
    std::cerr << "usage: LFD_SERVER=HOST:PORT lfd_smoke EXAMPLES_DIR\n";
    return 2;
  }
  const std::string ex = argv[1];
  const std::string name = "cpp-smoke-" + std::to_string(std::chrono::steady_clock::now().time_since_epoch().count() % 1000000);
  try {
    lfd::Client c(env);
    auto s = c.create(name, 2, "C++ smoke test");
    expect(s.name() == "skills/" + name && s.revision() == 1, "create " + s.name());

    auto demo = lfd::read_csv(ex + "/demo-1.csv");
    expect(demo.id == "demo-1" && demo.t.size() > 10 && demo.values[0].size() == 2,
           "read_csv: " + std::to_string(demo.t.size()) + " samples of (x, y)");
    auto up = c.upload_csv(name, {ex + "/demo-1.csv", ex + "/demo-2.csv", ex + "/demo-3.csv"});
    expect(up.demonstrations_received() == 3, "upload 3 CSV demonstrations in one stream");

    int events = 0;
    double last_fraction = -1;
    bool monotone = true;
    auto trained = c.train(name, lfd::TrainOptions::fixed(6), [&](const lfd::v1::TrainingProgress& p) {
      ++events;
      monotone = monotone && p.fraction() >= last_fraction;
      last_fraction = p.fraction();
    });
    expect(events > 0 && monotone, "train streams " + std::to_string(events) + " progress events, fraction non-decreasing");
    expect(trained.state() == lfd::v1::SKILL_STATE_TRAINED && trained.model().components_size() == 6,
           "trained with K = 6");

    lfd::ReproduceOptions o;
    o.obstacles = lfd::read_obstacles(ex + "/obstacles.json");
    expect(o.obstacles.size() == 3, "read_obstacles: 3 obstacles");
    const std::string bad = "/tmp/lfd-cpp-smoke-" + name + ".json";
    {
      std::ofstream f(bad);
      f << R"({"obstacles": [{"id": "o1", "sphere": {"center": [0, 0], "radius": 0.01, "colour": 1}}]})";
    }
    try {
      lfd::read_obstacles(bad);
      expect(false, "read_obstacles refuses an unknown key (no error)");
    } catch (const std::runtime_error& e) {
      const std::string m = e.what();
      expect(m.find(bad) != std::string::npos && m.find("colour") != std::string::npos,
             "read_obstacles names the file and the unknown key: " + m);
    }
    std::remove(bad.c_str());
    auto r = c.reproduce(name, o);
    const auto& v = r.verification();
    expect(r.trajectory_size() == 200 && r.reference_size() == 200, "reproduce: 200 waypoints");
    expect(v.success() && v.min_clearance() >= 0.001 - 1e-9 && v.goal_error() < 1e-3,
           "verified: min clearance " + std::to_string(v.min_clearance() * 1e3) + " mm");

    lfd::ReproduceOptions point = o;
    point.tool_radius = 0.0;
    auto rp = c.reproduce(name, point);
    bool differs = false;
    for (int i = 0; i < rp.trajectory_size() && !differs; ++i) {
      for (int k = 0; k < 2; ++k) {
        differs = differs || std::abs(rp.trajectory(i).position(k) - r.trajectory(i).position(k)) > 1e-12;
      }
    }
    expect(rp.verification().success() && differs, "point tool (tool_radius = 0) is planned as such");

    expect_code(grpc::NOT_FOUND, "unknown skill", [&] { c.get(name + "-missing"); });
    expect_code(grpc::ALREADY_EXISTS, "duplicate create", [&] { c.create(name, 2); });
    expect_code(grpc::INVALID_ARGUMENT, "3-D start on a 2-D skill", [&] {
      lfd::ReproduceOptions bad;
      bad.start = {0, 0, 0};
      c.reproduce(name, bad);
    });

    bool listed = false;
    for (const auto& k : c.list()) listed = listed || k.name() == "skills/" + name;
    expect(listed, "list shows the skill");
    c.remove(name);
    expect_code(grpc::NOT_FOUND, "deleted skill is gone", [&] { c.get(name); });
  } catch (const std::exception& e) {
    expect(false, std::string("unexpected error: ") + e.what());
  }
  std::cout << passed << " passed, " << failed << " failed\n";
  return failed == 0 ? 0 : 1;
}
