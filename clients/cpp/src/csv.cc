// Demonstration CSV files: a header row, then one sample per row.
#include <algorithm>
#include <cctype>
#include <cmath>
#include <fstream>
#include <sstream>

#include "lfd/client.h"

namespace lfd {

namespace {

std::vector<std::string> split(const std::string& line) {
  std::vector<std::string> out;
  std::stringstream ss(line);
  std::string f;
  while (std::getline(ss, f, ',')) {
    f.erase(0, f.find_first_not_of(" \t\r"));
    f.erase(f.find_last_not_of(" \t\r") + 1);
    out.push_back(f);
  }
  if (!line.empty() && line.back() == ',') out.emplace_back();
  return out;
}

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

std::string stem(const std::string& path) {
  auto slash = path.find_last_of('/');
  std::string base = slash == std::string::npos ? path : path.substr(slash + 1);
  auto dot = base.find_last_of('.');
  return dot == std::string::npos ? base : base.substr(0, dot);
}

}  // namespace

Demonstration read_csv(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path + ": cannot open");
  std::string line;
  size_t lineno = 0;
  std::vector<std::string> header;
  while (header.empty() && std::getline(in, line)) {
    ++lineno;
    if (line.empty() || line[0] == '#') continue;
    for (auto& h : split(line)) header.push_back(lower(h));
  }
  if (header.empty()) throw std::runtime_error(path + ":1: empty file; expected a header row like t,x,y");
  auto col = [&](const std::string& name) -> long {
    auto it = std::find(header.begin(), header.end(), name);
    return it == header.end() ? -1 : static_cast<long>(it - header.begin());
  };
  Demonstration d;
  d.id = stem(path);
  std::vector<std::string> cols;
  if (col("right_j0") >= 0) {
    d.space = v1::SAMPLE_SPACE_JOINT;
    for (int j = 0; j < 7; ++j) cols.push_back("right_j" + std::to_string(j));
    d.joint_names = cols;
  } else {
    cols = col("z") >= 0 ? std::vector<std::string>{"x", "y", "z"} : std::vector<std::string>{"x", "y"};
  }
  const long ti = col("t");
  if (ti < 0) throw std::runtime_error(path + ":" + std::to_string(lineno) + ": no 't' column in the header");
  std::vector<long> idx;
  for (const auto& c : cols) {
    long i = col(c);
    if (i < 0) {
      throw std::runtime_error(path + ":" + std::to_string(lineno) + ": missing column '" + c + "'");
    }
    idx.push_back(i);
  }
  while (std::getline(in, line)) {
    ++lineno;
    if (line.empty() || line[0] == '#' || line == "\r") continue;
    auto f = split(line);
    const std::string where = path + ":" + std::to_string(lineno) + ": ";
    if (f.size() != header.size()) {
      throw std::runtime_error(where + std::to_string(f.size()) + " fields, the header has " +
                               std::to_string(header.size()));
    }
    auto num = [&](long i) {
      size_t used = 0;
      double v = 0;
      try {
        v = std::stod(f[i], &used);
      } catch (const std::exception&) {
        used = 0;
      }
      if (used != f[i].size() || f[i].empty() || !std::isfinite(v)) {
        throw std::runtime_error(where + "'" + f[i] + "' in column '" + header[i] +
                                 "' is not a finite number");
      }
      return v;
    };
    d.t.push_back(num(ti));
    std::vector<double> row;
    for (long i : idx) row.push_back(num(i));
    d.values.push_back(std::move(row));
  }
  if (d.t.empty()) throw std::runtime_error(path + ": no samples after the header");
  return d;
}

}  // namespace lfd
