// lfd::Client: the skill-service verbs over the generated gRPC stub.
#include "lfd/client.h"

#include <algorithm>

namespace lfd {

namespace {

// Samples per upload message: far below the server's 4 MiB message limit.
constexpr size_t kChunkSamples = 2000;

std::string strip_scheme(std::string a) {
  for (const char* p : {"http://", "grpc://"}) {
    const std::string s(p);
    if (a.rfind(s, 0) == 0) return a.substr(s.size());
  }
  return a;
}

void check(const char* rpc, const grpc::Status& s) {
  if (!s.ok()) throw Error(rpc, s);
}

const char* code_name(grpc::StatusCode c) {
  switch (c) {
    case grpc::OK: return "OK";
    case grpc::CANCELLED: return "CANCELLED";
    case grpc::UNKNOWN: return "UNKNOWN";
    case grpc::INVALID_ARGUMENT: return "INVALID_ARGUMENT";
    case grpc::DEADLINE_EXCEEDED: return "DEADLINE_EXCEEDED";
    case grpc::NOT_FOUND: return "NOT_FOUND";
    case grpc::ALREADY_EXISTS: return "ALREADY_EXISTS";
    case grpc::PERMISSION_DENIED: return "PERMISSION_DENIED";
    case grpc::UNAUTHENTICATED: return "UNAUTHENTICATED";
    case grpc::RESOURCE_EXHAUSTED: return "RESOURCE_EXHAUSTED";
    case grpc::FAILED_PRECONDITION: return "FAILED_PRECONDITION";
    case grpc::ABORTED: return "ABORTED";
    case grpc::OUT_OF_RANGE: return "OUT_OF_RANGE";
    case grpc::UNIMPLEMENTED: return "UNIMPLEMENTED";
    case grpc::INTERNAL: return "INTERNAL";
    case grpc::UNAVAILABLE: return "UNAVAILABLE";
    case grpc::DATA_LOSS: return "DATA_LOSS";
    default: return "UNRECOGNISED";
  }
}

}  // namespace

Error::Error(const std::string& what_rpc, const grpc::Status& status)
    : std::runtime_error(what_rpc + ": " + code_name(status.error_code()) + ": " +
                         status.error_message()),
      code_(status.error_code()),
      message_(status.error_message()) {}

std::string resource_name(const std::string& name) {
  return name.rfind("skills/", 0) == 0 ? name : "skills/" + name;
}

Client::Client(const std::string& address, std::chrono::milliseconds timeout)
    : timeout_(timeout) {
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(64 << 20);
  args.SetMaxSendMessageSize(64 << 20);
  channel_ = grpc::CreateCustomChannel(strip_scheme(address), grpc::InsecureChannelCredentials(),
                                       args);
  stub_ = v1::SkillService::NewStub(channel_);
}

void Client::deadline(grpc::ClientContext& ctx) const {
  ctx.set_deadline(std::chrono::system_clock::now() + timeout_);
}

v1::Skill Client::create(const std::string& name, int dimension, const std::string& description) {
  v1::CreateSkillRequest req;
  req.set_skill_id(name);
  req.mutable_skill()->set_dimension(dimension);
  req.mutable_skill()->set_description(description);
  v1::CreateSkillResponse resp;
  grpc::ClientContext ctx;
  deadline(ctx);
  check("CreateSkill", stub_->CreateSkill(&ctx, req, &resp));
  return resp.skill();
}

v1::Skill Client::get(const std::string& name, uint64_t revision) {
  v1::GetSkillRequest req;
  req.set_name(resource_name(name));
  req.set_revision(revision);
  v1::GetSkillResponse resp;
  grpc::ClientContext ctx;
  deadline(ctx);
  check("GetSkill", stub_->GetSkill(&ctx, req, &resp));
  return resp.skill();
}

std::vector<v1::Skill> Client::list() {
  std::vector<v1::Skill> out;
  std::string token;
  do {
    v1::ListSkillsRequest req;
    req.set_page_size(200);
    req.set_page_token(token);
    v1::ListSkillsResponse resp;
    grpc::ClientContext ctx;
    deadline(ctx);
    check("ListSkills", stub_->ListSkills(&ctx, req, &resp));
    out.insert(out.end(), resp.skills().begin(), resp.skills().end());
    token = resp.next_page_token();
  } while (!token.empty());
  return out;
}

void Client::remove(const std::string& name) {
  v1::DeleteSkillRequest req;
  req.set_name(resource_name(name));
  v1::DeleteSkillResponse resp;
  grpc::ClientContext ctx;
  deadline(ctx);
  check("DeleteSkill", stub_->DeleteSkill(&ctx, req, &resp));
}

v1::UploadDemonstrationsResponse Client::upload(const std::string& name,
                                                const std::vector<Demonstration>& demos,
                                                bool replace) {
  v1::UploadDemonstrationsResponse resp;
  grpc::ClientContext ctx;
  deadline(ctx);
  auto writer = stub_->UploadDemonstrations(&ctx, &resp);
  bool first = true;
  for (const auto& d : demos) {
    for (size_t k = 0; k < std::max<size_t>(d.t.size(), 1); k += kChunkSamples) {
      v1::UploadDemonstrationsRequest msg;
      if (first) {
        msg.set_skill(resource_name(name));
        msg.set_replace(replace);
        first = false;
      }
      auto* chunk = msg.mutable_chunk();
      chunk->set_demonstration_id(d.id);
      chunk->set_space(d.space);
      if (k == 0) {
        for (const auto& j : d.joint_names) chunk->add_joint_names(j);
      }
      for (size_t i = k; i < std::min(d.t.size(), k + kChunkSamples); ++i) {
        auto* s = chunk->add_samples();
        s->set_t(d.t[i]);
        for (double v : d.values[i]) s->add_values(v);
      }
      if (!writer->Write(msg)) break;  // the server ended the stream; Finish() says why
    }
  }
  writer->WritesDone();
  check("UploadDemonstrations", writer->Finish());
  return resp;
}

v1::UploadDemonstrationsResponse Client::upload_csv(const std::string& name,
                                                    const std::vector<std::string>& paths,
                                                    bool replace) {
  std::vector<Demonstration> demos;
  demos.reserve(paths.size());
  for (const auto& p : paths) demos.push_back(read_csv(p));
  return upload(name, demos, replace);
}

v1::Skill Client::train(const std::string& name, const TrainOptions& o,
                        const ProgressFn& on_progress) {
  v1::TrainSkillRequest req;
  req.set_name(resource_name(name));
  auto* cfg = req.mutable_config();
  cfg->set_seed(o.seed);
  if (o.fixed_components > 0) {
    cfg->set_fixed_components(o.fixed_components);
  } else if (o.max_components > 0 || o.criterion != v1::CRITERION_BIC) {
    auto* sel = cfg->mutable_selection();
    sel->set_criterion(o.criterion);
    sel->set_min_components(1);
    sel->set_max_components(o.max_components);
  }
  grpc::ClientContext ctx;
  deadline(ctx);
  auto reader = stub_->TrainSkill(&ctx, req);
  v1::TrainSkillResponse msg;
  std::optional<v1::Skill> skill;
  while (reader->Read(&msg)) {
    if (msg.has_progress()) {
      if (on_progress) on_progress(msg.progress());
    } else if (msg.has_skill()) {
      skill = msg.skill();  // the last message
    }
  }
  check("TrainSkill", reader->Finish());
  if (!skill) {
    throw Error("TrainSkill", grpc::Status(grpc::StatusCode::INTERNAL,
                                           "the stream ended without the trained skill"));
  }
  return *skill;
}

v1::ReproduceResponse Client::reproduce(const std::string& name, const ReproduceOptions& o) {
  v1::ReproduceRequest req;
  req.set_name(resource_name(name));
  for (double v : o.start) req.add_start(v);
  for (double v : o.goal) req.add_goal(v);
  for (const auto& ob : o.obstacles) *req.add_obstacles() = ob;
  req.set_steps(o.steps);
  if (o.tool_radius) req.set_tool_radius(*o.tool_radius);
  if (o.margin) req.set_margin(*o.margin);
  req.set_method(o.method);
  v1::ReproduceResponse resp;
  grpc::ClientContext ctx;
  deadline(ctx);
  check("Reproduce", stub_->Reproduce(&ctx, req, &resp));
  return resp;
}

}  // namespace lfd
