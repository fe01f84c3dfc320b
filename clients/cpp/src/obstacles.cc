// Obstacles files `{"obstacles": [...]}`: the scenario format's sphere, box
// and capsule objects are the proto3 JSON form of lfd.v1.Obstacle, so
// protobuf's JSON parser reads them (field names as written, strictly).
#include <fstream>
#include <sstream>

#include <google/protobuf/util/json_util.h>

#include "lfd/client.h"

namespace lfd {

std::vector<v1::Obstacle> read_obstacles(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path + ": cannot open");
  std::stringstream text;
  text << in.rdbuf();
  v1::ReproduceRequest holder;  // its only field set here is `obstacles`
  google::protobuf::util::JsonParseOptions opts;
  opts.ignore_unknown_fields = false;
  auto st = google::protobuf::util::JsonStringToMessage(text.str(), &holder, opts);
  if (!st.ok()) {
    throw std::runtime_error(path + ": not an obstacles file {\"obstacles\": [...]} of spheres, boxes and capsules: " +
                             std::string(st.message()));
  }
  std::vector<v1::Obstacle> out(holder.obstacles().begin(), holder.obstacles().end());
  holder.clear_obstacles();
  if (holder.ByteSizeLong() != 0) {
    throw std::runtime_error(path + ": only the key \"obstacles\" is allowed");
  }
  return out;
}

}  // namespace lfd
