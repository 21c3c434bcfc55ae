// End-to-end tests of `blockflow serve`: the real program on a free port of 127.0.0.1, spoken
// to over HTTP with cpp-httplib's client. Runs that must be caught mid-way are held by the
// "hold" fixture plugin; no test waits for a time to pass.
#include <cmath>
#include <string>
#include <vector>

#include "support.hpp"

// After Eigen (support.hpp): <resolv.h>, which httplib.h includes, defines _res, a name Eigen
// uses for parameters.
#include <httplib.h>

namespace blockflow::test {
namespace {

std::string example() {
  return read_file(source_dir() / "graphs/examples/delayed_sine.json");
}

/// A `blockflow serve --port 0 --root <root>` process and a client that knows its token.
class Server {
 public:
  explicit Server(const std::filesystem::path& root, std::vector<std::string> extra = {}) {
    std::vector<std::string> args = {"serve", "--port", "0", "--root", root.string()};
    args.insert(args.end(), extra.begin(), extra.end());
    pid_ = spawn_cli(args, out_ / "stdout", out_ / "stderr");
    // The first line on stdout is the URL; the wait is for that line (5 minutes: a safety net).
    const auto give_up = std::chrono::steady_clock::now() + std::chrono::minutes(5);
    for (std::string text;; std::this_thread::sleep_for(std::chrono::milliseconds(1))) {
      text = read_file(out_ / "stdout");
      if (const auto nl = text.find('\n'); nl != std::string::npos) {
        url_ = text.substr(0, nl);
        break;
      }
      if (has_ended(pid_) || std::chrono::steady_clock::now() > give_up) {
        ADD_FAILURE() << "blockflow serve printed no URL: " << read_file(out_ / "stderr");
        return;
      }
    }
    const std::string prefix = "http://127.0.0.1:";
    EXPECT_TRUE(url_.starts_with(prefix)) << url_;
    port_ = std::stoi(url_.substr(prefix.size()));
    token_ = url_.substr(url_.find("/?token=") + 8);
  }
  ~Server() {
    if (pid_ > 0 && !has_ended(pid_)) ::kill(pid_, SIGTERM);
    if (pid_ > 0) wait_for(pid_);
  }
  /// Waits for the process to end: its exit status.
  int wait() {
    const int status = wait_for(pid_);
    pid_ = -1;
    return status;
  }
  Server(const Server&) = delete;
  Server& operator=(const Server&) = delete;

  /// A client that sends the token as `Authorization: Bearer`.
  httplib::Client client(bool with_token = true) const {
    httplib::Client c("127.0.0.1", port_);
    if (with_token) c.set_bearer_token_auth(token_);
    c.set_read_timeout(300);
    return c;
  }
  json get(const std::string& path) const {
    auto r = client().Get(path);
    EXPECT_TRUE(r) << path;
    return r ? json::parse(r->body) : json();
  }
  json post(const std::string& path, const json& body, int* status = nullptr) const {
    auto r = client().Post(path, body.dump(), "application/json");
    EXPECT_TRUE(r) << path;
    if (status) *status = r ? r->status : -1;
    return r ? json::parse(r->body) : json();
  }
  /// Follows a job's event stream to its end; the summary of its "done" event.
  json wait_done(const std::string& path) const {
    std::string stream;
    auto r = client().Get(path + "/events", [&](const char* data, std::size_t n) {
      stream.append(data, n);
      return true;
    });
    EXPECT_TRUE(r);
    const std::string done = "event: done\ndata: ";
    const auto at = stream.find(done);
    if (at == std::string::npos) {
      ADD_FAILURE() << "no done event in: " << stream;
      return json();
    }
    const auto start = at + done.size();
    return json::parse(stream.substr(start, stream.find('\n', start) - start));
  }

  pid_t pid() const { return pid_; }
  int port() const { return port_; }
  const std::string& token() const { return token_; }
  const std::string& url() const { return url_; }
  std::string err() const { return read_file(out_ / "stderr"); }

 private:
  TempDir out_;
  pid_t pid_ = -1;
  int port_ = 0;
  std::string url_, token_;
};

TEST(Serve, FirstLineIsTheUrlWithAToken) {
  TempDir root;
  const Server s(root.path());
  EXPECT_THAT(s.url(),
              testing::MatchesRegex("http://127\\.0\\.0\\.1:[0-9]+/\\?token=[0-9a-f]{32}"));
}

TEST(Serve, EveryRequestWithoutTheTokenIs403) {
  TempDir root;
  const Server s(root.path());
  for (const char* path : {"/", "/api/blocks", "/api/schema", "/api/files/", "/api/runs/1"}) {
    auto r = s.client(false).Get(path);
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 403) << path;
  }
  auto wrong = s.client(false).Get("/api/blocks?token=" + std::string(32, '0'));
  ASSERT_TRUE(wrong);
  EXPECT_EQ(wrong->status, 403);
  auto post = s.client(false).Post("/api/runs", R"({"path": "g.json"})", "application/json");
  ASSERT_TRUE(post);
  EXPECT_EQ(post->status, 403);
  // With it, in the query or as a bearer token.
  auto query = s.client(false).Get("/api/blocks?token=" + s.token());
  ASSERT_TRUE(query);
  EXPECT_EQ(query->status, 200);
  auto bearer = s.client().Get("/api/blocks");
  ASSERT_TRUE(bearer);
  EXPECT_EQ(bearer->status, 200);
}

TEST(Serve, AForeignHostHeaderIsRefused) {
  TempDir root;
  const Server s(root.path());
  for (const char* host : {"evil.example", "127.0.0.1.evil.example", "localhost.evil"}) {
    auto r = s.client().Get("/api/blocks", {{"Host", host}});
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 403) << host;
    EXPECT_TRUE(contains(r->body, "Host")) << r->body;
  }
  auto local = s.client().Get("/api/blocks", {{"Host", "localhost:" + std::to_string(s.port())}});
  ASSERT_TRUE(local);
  EXPECT_EQ(local->status, 200);
}

TEST(Serve, BlocksAndSchemaAreTheCliOutput) {
  TempDir root;
  const Server s(root.path());
  const auto blocks = run_cli("blocks --json");
  ASSERT_EQ(blocks.status, 0) << blocks.err;
  EXPECT_EQ(s.get("/api/blocks"), json::parse(blocks.out));
  const auto schema = run_cli("blocks --schema");
  ASSERT_EQ(schema.status, 0) << schema.err;
  EXPECT_EQ(s.get("/api/schema"), json::parse(schema.out));
}

// Every graph of the bad-input catalogue that takes no extra arguments: the verdict and the
// words are those of `blockflow validate`, for the file named by path and for its text.
TEST(Serve, ValidateSaysWhatTheCliSays) {
  TempDir root;
  std::size_t cases = 0;
  for (const auto& e : std::filesystem::directory_iterator(source_dir() / "tests/bad_graphs"))
    if (e.path().extension() == ".json" || e.path().extension() == ".expect")
      std::filesystem::copy_file(e.path(), root / e.path().filename().string());
  const Server s(root.path());
  for (const auto& e : std::filesystem::directory_iterator(root.path())) {
    if (e.path().extension() != ".json") continue;
    const std::string expect =
        read_file(std::filesystem::path(e.path()).replace_extension(".expect"));
    if (std::count(expect.begin(), expect.end(), '\n') > 1) continue;  // takes --set or flags
    const std::string name = e.path().filename().string();
    const auto cli =
        run_command("cd " + root.path().string() + " && " + BLOCKFLOW_EXE + " validate " + name);
    ASSERT_EQ(cli.status, 2) << name << ": " << cli.err;
    const json by_path = s.post("/api/validate", {{"path", name}});
    EXPECT_EQ(by_path["ok"], false) << name;
    EXPECT_EQ(by_path["error"]["line"].get<std::string>() + "\n", cli.err) << name;
    const json by_text = s.post("/api/validate", {{"path", name}, {"graph", read_file(e.path())}});
    EXPECT_EQ(by_text["error"]["line"].get<std::string>() + "\n", cli.err) << name;
    ++cases;
  }
  EXPECT_GT(cases, 50u);
  // A document (not its text) is read in its own order, and gets the CLI's words too.
  const std::string two =
      R"({"format": "blockflow-graph/1", "simulation": {"t_end": 1, "dt": 0.1},
          "blocks": {"zeta": {"type": "gain", "params": {"k": "x"}},
                     "alpha": {"type": "gain", "params": {"k": "y"}}}})";
  write_file(root / "two.json", two);
  const auto cli_two =
      run_command("cd " + root.path().string() + " && " + BLOCKFLOW_EXE + " validate two.json");
  auto r = s.client().Post("/api/validate", R"({"path": "two.json", "graph": )" + two + "}",
                           "application/json");
  ASSERT_TRUE(r);
  EXPECT_EQ(json::parse(r->body)["error"]["line"].get<std::string>() + "\n", cli_two.err);
  // And a good graph, with a --set as "set".
  write_file(root / "good.json", example());
  const auto cli = run_command("cd " + root.path().string() + " && " + BLOCKFLOW_EXE +
                               " validate good.json --set simulation.t_end=5");
  ASSERT_EQ(cli.status, 0) << cli.err;
  const json ok =
      s.post("/api/validate", {{"path", "good.json"}, {"set", {{"simulation.t_end", 5}}}});
  EXPECT_EQ(ok["ok"], true);
  EXPECT_EQ(ok["line"].get<std::string>() + "\n", cli.out);
  // A --set that names no parameter is refused as the CLI refuses it.
  const json bad = s.post("/api/validate", {{"path", "good.json"}, {"set", {{"delay.nope", 1}}}});
  const auto cli_bad = run_command("cd " + root.path().string() + " && " + BLOCKFLOW_EXE +
                                   " validate good.json --set delay.nope=1");
  EXPECT_EQ(bad["error"]["line"].get<std::string>() + "\n", cli_bad.err);
  EXPECT_EQ(bad["error"]["pointer"], "--set delay.nope=1");
}

TEST(Serve, ARunsSummaryIsTheCliSummary) {
  TempDir root;
  write_file(root / "g.json", example());
  const Server s(root.path());
  int status = 0;
  const json started =
      s.post("/api/runs", {{"path", "g.json"}, {"set", {{"delay.delay", 0.3}}}}, &status);
  ASSERT_EQ(status, 201) << started;
  const std::string id = started["id"];
  const json done = s.wait_done("/api/runs/" + id);
  const json summary = s.get("/api/runs/" + id);
  EXPECT_EQ(done, summary);
  EXPECT_EQ(summary["status"], "completed");
  EXPECT_EQ(summary["steps"], 20000);
  EXPECT_EQ(summary["out_dir"], "out/g");
  EXPECT_EQ(summary["output_files"], json::array({"out/g/out.csv"}));
  // The same keys as `blockflow run --json`, and the sinks beside them.
  TempDir cli_root;
  write_file(cli_root / "g.json", example());
  const auto cli = run_command("cd " + cli_root.path().string() + " && " + BLOCKFLOW_EXE +
                               " run --json g.json --set delay.delay=0.3");
  ASSERT_EQ(cli.status, 0) << cli.err;
  json expected = json::parse(cli.out);
  for (const auto& [key, value] : expected.items())
    if (key != "timings") {
      EXPECT_EQ(summary[key], value) << key;
    }
  EXPECT_EQ(summary["sinks"], json::parse(R"([{"id": "sink", "type": "csv_sink",
                             "columns": ["t", "delay.y", "source.y"]}])"));
  EXPECT_EQ(read_file(root / "out/g/out.csv"), read_file(cli_root / "out/g/out.csv"));
}

TEST(Serve, ABadGraphIsRefusedWhenTheRunIsAskedFor) {
  TempDir root;
  const Server s(root.path());
  int status = 0;
  const json r = s.post("/api/runs", {{"graph", R"({"format": "blockflow-graph/1"})"}}, &status);
  EXPECT_EQ(status, 400);
  EXPECT_EQ(r["error"]["file"], "graph.json");
  EXPECT_EQ(r["error"]["pointer"], "/simulation");
  const json none = s.post("/api/runs", {{"path", "missing.json"}}, &status);
  EXPECT_EQ(status, 400);
  EXPECT_TRUE(contains(none["error"]["line"], "missing.json")) << none;
}

TEST(Serve, ASinksColumnsWholeAndDecimated) {
  TempDir root;
  write_file(root / "g.json", example());
  const Server s(root.path());
  const std::string id = s.post("/api/runs", {{"path", "g.json"}})["id"];
  ASSERT_EQ(s.wait_done("/api/runs/" + id)["status"], "completed");
  // Whole: every row of the CSV file, exactly.
  const json whole = s.get("/api/runs/" + id + "/sinks/sink");
  EXPECT_EQ(whole["columns"], json::array({"t", "delay.y", "source.y"}));
  EXPECT_EQ(whole["rows"], 2001);
  EXPECT_EQ(whole["decimated"], false);
  const std::vector<double> numbers = csv_numbers(read_file(root / "out/g/out.csv"));
  ASSERT_EQ(numbers.size(), 3u * 2001);
  for (std::size_t r = 0; r < 2001; ++r)
    for (std::size_t c = 0; c < 3; ++c)
      ASSERT_EQ(whole["data"][c][r].get<double>(), numbers[3 * r + c]) << r << "," << c;
  // Decimated to 10 pixel columns: two points each, the minimum and the maximum of its rows.
  const json few = s.get("/api/runs/" + id + "/sinks/sink?points=10&columns=source.y");
  EXPECT_EQ(few["columns"], json::array({"t", "source.y"}));
  EXPECT_EQ(few["decimated"], true);
  ASSERT_EQ(few["data"][1].size(), 20u);
  for (std::size_t b = 0; b < 10; ++b) {
    const std::size_t first = 2001 * b / 10, last = 2001 * (b + 1) / 10;
    double mn = INFINITY, mx = -INFINITY;
    for (std::size_t r = first; r < last; ++r) {
      mn = std::min(mn, numbers[3 * r + 2]);
      mx = std::max(mx, numbers[3 * r + 2]);
    }
    EXPECT_EQ(few["data"][0][2 * b].get<double>(), numbers[3 * first]);
    EXPECT_EQ(few["data"][1][2 * b].get<double>(), mn);
    EXPECT_EQ(few["data"][1][2 * b + 1].get<double>(), mx);
  }
  // A time window.
  const json window = s.get("/api/runs/" + id + "/sinks/sink?from=1&to=2");
  EXPECT_EQ(window["rows"], 101);
  // As .npy: numpy reads the whole table.
  auto npy = s.client().Get("/api/runs/" + id + "/sinks/sink.npy");
  ASSERT_TRUE(npy);
  EXPECT_EQ(npy->status, 200);
  TempDir tmp;
  write_file(tmp / "sink.npy", npy->body);
  const auto py = run_command(std::string(kPython) + " -c \"import numpy; a = numpy.load('" +
                              (tmp / "sink.npy").string() + "'); print(a.shape, a[2000, 0])\"");
  ASSERT_EQ(py.status, 0) << py.err;
  EXPECT_EQ(py.out, "(2001, 3) 20.0\n");
  EXPECT_EQ(npy->get_header_value("X-Blockflow-Columns"), R"(["t","delay.y","source.y"])");
  auto missing = s.client().Get("/api/runs/" + id + "/sinks/source");
  ASSERT_TRUE(missing);
  EXPECT_EQ(missing->status, 404);
}

TEST(Serve, OldRunsRecordingsAreLetGoToStayWithinTheBufferBudget) {
  // A run's sink keeps 2001 rows of 3 doubles (47 KiB): a budget of 0.07 MiB keeps one run's.
  TempDir root;
  write_file(root / "g.json", example());
  const Server s(root.path(), {"--max-buffer-mb", "0.07"});
  const std::string first = s.post("/api/runs", {{"path", "g.json"}, {"out", "a"}})["id"];
  ASSERT_EQ(s.wait_done("/api/runs/" + first)["status"], "completed");
  auto kept = s.client().Get("/api/runs/" + first + "/sinks/sink?points=10");
  ASSERT_TRUE(kept);
  EXPECT_EQ(kept->status, 200);
  const std::string second = s.post("/api/runs", {{"path", "g.json"}, {"out", "b"}})["id"];
  ASSERT_EQ(s.wait_done("/api/runs/" + second)["status"], "completed");
  auto gone = s.client().Get("/api/runs/" + first + "/sinks/sink");
  ASSERT_TRUE(gone);
  EXPECT_EQ(gone->status, 410);
  EXPECT_NE(gone->body.find("--max-buffer-mb"), std::string::npos) << gone->body;
  EXPECT_EQ(s.get("/api/runs/" + first)["status"], "completed");  // its summary stays
  auto newest = s.client().Get("/api/runs/" + second + "/sinks/sink?points=10");
  ASSERT_TRUE(newest);
  EXPECT_EQ(newest->status, 200);
}

TEST(Serve, FilesAreReadAndWrittenUnderTheRootOnly) {
  TempDir root, outside;
  write_file(outside / "secret.json", "{}");
  std::filesystem::create_directory_symlink(outside.path(), root / "link");
  const Server s(root.path());
  auto c = s.client();
  auto put = c.Put("/api/files/sub/g.json", example(), "application/json");
  ASSERT_TRUE(put);
  EXPECT_EQ(put->status, 200) << put->body;
  EXPECT_EQ(read_file(root / "sub/g.json"), example());
  auto get = c.Get("/api/files/sub/g.json");
  ASSERT_TRUE(get);
  EXPECT_EQ(get->body, example());
  const json listing = s.get("/api/files/sub");
  EXPECT_EQ(listing["entries"], json::parse(R"([{"name": "g.json", "type": "file", "bytes": )" +
                                            std::to_string(example().size()) + "}]"));
  for (const std::string path :
       {"/api/files/%2e%2e/secret.json", "/api/files/sub/%2e%2e/%2e%2e/x.json",
        "/api/files/%2Ftmp%2Fx.json", "/api/files/link/secret.json"}) {
    auto r = c.Get(path);
    ASSERT_TRUE(r) << path;
    EXPECT_EQ(r->status, 400) << path << ": " << r->body;
    auto w = c.Put(path, "{}", "application/json");
    ASSERT_TRUE(w) << path;
    EXPECT_EQ(w->status, 400) << path << ": " << w->body;
  }
  EXPECT_EQ(read_file(outside / "secret.json"), "{}");
  EXPECT_FALSE(std::filesystem::exists(outside / "x.json"));
  // A run's graph and output folder are held to the root too.
  int status = 0;
  s.post("/api/runs", {{"path", "link/secret.json"}}, &status);
  EXPECT_EQ(status, 400);
  s.post("/api/runs", {{"path", "sub/g.json"}, {"out", "../elsewhere"}}, &status);
  EXPECT_EQ(status, 400);
}

/// The paper graph held at t = 1 by the hold fixture.
std::string held_graph(const Hold& hold) {
  json g = json::parse(read_file(source_dir() / "graphs/paper/two_step_fig4-6.json"));
  g["blocks"]["hold"] = hold.block(1);
  g["connections"].push_back({{"from", "source.y"}, {"to", "hold.u"}});
  return g.dump();
}

TEST(Serve, AHeldRunIsStoppedByDelete) {
  TempDir root;
  const Hold hold;
  write_file(root / "held.json", held_graph(hold));
  const Server s(root.path(), {"--plugin-path", Hold::plugin_dir().string()});
  int status = 0;
  const json started = s.post("/api/runs", {{"path", "held.json"}}, &status);
  ASSERT_EQ(status, 201) << started;
  const std::string id = started["id"];
  ASSERT_TRUE(hold.wait(1, s.pid()));
  EXPECT_EQ(s.get("/api/runs/" + id)["status"], "running");
  auto del = s.client().Delete("/api/runs/" + id);
  ASSERT_TRUE(del);
  EXPECT_EQ(del->status, 202);
  hold.release();
  const json done = s.wait_done("/api/runs/" + id);
  EXPECT_EQ(done["status"], "interrupted");
  EXPECT_LT(done["t_final"].get<double>(), 20.0);
  EXPECT_TRUE(std::filesystem::exists(root / "out/held/two_step_fig4-6.csv.partial"));
  EXPECT_FALSE(std::filesystem::exists(root / "out/held/two_step_fig4-6.csv"));
  // The rows so far are still there to plot.
  const json rows = s.get("/api/runs/" + id + "/sinks/sink?points=100");
  EXPECT_GT(rows["rows"].get<int>(), 0) << rows;
}

TEST(Serve, ASecondRunIntoTheSameFolderIsRefusedWhileTheFirstHoldsIt) {
  TempDir root;
  const Hold hold;
  write_file(root / "held.json", held_graph(hold));
  const Server s(root.path(), {"--plugin-path", Hold::plugin_dir().string()});
  const std::string id = s.post("/api/runs", {{"path", "held.json"}})["id"];
  ASSERT_TRUE(hold.wait(1, s.pid()));
  int status = 0;
  const json second = s.post("/api/runs", {{"path", "held.json"}}, &status);
  EXPECT_EQ(status, 400);
  EXPECT_TRUE(contains(second["error"]["message"], "is in use by another blockflow run"));
  hold.release();
  EXPECT_EQ(s.wait_done("/api/runs/" + id)["status"], "completed");
}

TEST(Serve, ProgressArrivesAsEvents) {
  TempDir root;
  const Hold hold;
  write_file(root / "held.json", held_graph(hold));
  const Server s(root.path(), {"--plugin-path", Hold::plugin_dir().string()});
  const std::string id = s.post("/api/runs", {{"path", "held.json"}})["id"];
  ASSERT_TRUE(hold.wait(1, s.pid()));
  // While held at t = 1, the stream says so; then the run goes on to its summary.
  std::string stream;
  bool released = false;
  auto r = s.client().Get("/api/runs/" + id + "/events", [&](const char* data, std::size_t n) {
    stream.append(data, n);
    if (!released && stream.find("event: progress") != std::string::npos) {
      released = true;
      hold.release();
    }
    return true;
  });
  ASSERT_TRUE(r);
  EXPECT_EQ(r->get_header_value("Content-Type"), "text/event-stream");
  const auto first = stream.find("event: progress\ndata: ");
  ASSERT_NE(first, std::string::npos) << stream;
  const auto start = first + 22;
  const json p = json::parse(stream.substr(start, stream.find('\n', start) - start));
  EXPECT_GE(p["t"].get<double>(), 0.0);
  EXPECT_LE(p["t"].get<double>(), 1.0);
  EXPECT_EQ(p["t_end"], 20.0);
  EXPECT_TRUE(contains(stream, "event: done\ndata: {"));
}

TEST(Serve, CtrlCStopsTheServerAndItsRunsKeepingTheirOutputs) {
  TempDir root;
  const Hold hold;
  write_file(root / "held.json", held_graph(hold));
  Server s(root.path(), {"--plugin-path", Hold::plugin_dir().string()});
  s.post("/api/runs", {{"path", "held.json"}});
  ASSERT_TRUE(hold.wait(1, s.pid()));
  ASSERT_TRUE(send_signal(s.pid(), SIGINT));
  // Released once the server has told its runs to stop (it says so), so that the run stops at
  // the step it holds at.
  while (s.err().find("stopping (1 runs running)") == std::string::npos && !has_ended(s.pid()))
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  hold.release();
  EXPECT_EQ(s.wait(), 0);
  EXPECT_TRUE(contains(s.err(), "stopped (1 runs interrupted"));
  EXPECT_TRUE(std::filesystem::exists(root / "out/held/two_step_fig4-6.csv.partial"));
  EXPECT_TRUE(std::filesystem::exists(root / "out/held/metrics.json.partial"));
}

TEST(Serve, AStudyRunsWithItsSummaryAndRunsTable) {
  TempDir root;
  std::filesystem::copy(source_dir() / "graphs", root / "graphs",
                        std::filesystem::copy_options::recursive);
  const Server s(root.path());
  int status = 0;
  const json started =
      s.post("/api/studies", {{"path", "graphs/studies/noise_vs_gain.json"}, {"jobs", 2}}, &status);
  ASSERT_EQ(status, 201) << started;
  const std::string id = started["id"];
  const json done = s.wait_done("/api/studies/" + id);
  EXPECT_EQ(done["status"], "completed") << done;
  EXPECT_EQ(done["runs"], 72);
  EXPECT_EQ(s.get("/api/studies/" + id + "/summary"), done["summary"]);
  const json runs = s.get("/api/studies/" + id + "/runs");
  EXPECT_EQ(runs["rows"].size(), 72u);
  EXPECT_EQ(runs["columns"][0], "run");
}

TEST(Serve, AHeldStudyIsStoppedByDeleteKeepingItsFinishedRuns) {
  TempDir root;
  const Hold hold;
  write_file(root / "held.json", held_graph(hold));
  write_file(root / "study.json", R"({"format": "blockflow-study/1", "graph": "held.json",
                                      "grid": {"diff.delta": [0.5, 0.4, 0.3]}})");
  const Server s(root.path(), {"--plugin-path", Hold::plugin_dir().string()});
  int status = 0;
  const json started = s.post("/api/studies", {{"path", "study.json"}, {"jobs", 1}}, &status);
  ASSERT_EQ(status, 201) << started;
  const std::string id = started["id"];
  EXPECT_EQ(started["out_dir"], "out/study");
  ASSERT_TRUE(hold.wait(1, s.pid()));
  EXPECT_EQ(s.get("/api/studies/" + id)["status"], "running");
  auto del = s.client().Delete("/api/studies/" + id);
  ASSERT_TRUE(del);
  EXPECT_EQ(del->status, 202);
  hold.release();
  const json done = s.wait_done("/api/studies/" + id);
  EXPECT_EQ(done["status"], "interrupted") << done;
  EXPECT_TRUE(done["summary"].is_null());
  EXPECT_TRUE(std::filesystem::exists(root / "out/study/runs.csv.partial"));
  auto summary = s.client().Get("/api/studies/" + id + "/summary");
  ASSERT_TRUE(summary);
  EXPECT_EQ(summary->body, "null");
  // The runs table is the log of the finished runs: none, the first one having been stopped.
  const json runs = s.get("/api/studies/" + id + "/runs");
  EXPECT_EQ(runs["columns"][0], "run");
  EXPECT_EQ(runs["columns"][3], "diff.delta");
  EXPECT_EQ(runs["rows"], json::array()) << runs;
}

}  // namespace
}  // namespace blockflow::test
