// The output file that every sink, study and figure writes through (blockflow/output_file.hpp),
// and the one CSV dialect they read and write (blockflow/csv.hpp).
#include <fcntl.h>
#include <unistd.h>

#include "blockflow/csv.hpp"
#include "blockflow/output_file.hpp"
#include "support.hpp"

namespace {

using namespace blockflow;
using namespace blockflow::test;
namespace fs = std::filesystem;

TEST(CreateNewFile, RefusesAFileOrALinkAtItsName) {
  TempDir dir;
  const fs::path file = dir / "a.partial", target = dir / "target";
  { const FileDescriptor made = create_new_file(file); }
  EXPECT_TRUE(fs::is_regular_file(file));
  EXPECT_THAT(what_of([&] { create_new_file(file); }),
              testing::HasSubstr("cannot create '" + file.string() + "': File exists"));
  // A link is neither followed nor replaced, even when it points nowhere yet.
  const fs::path link = dir / "b.partial";
  fs::create_symlink(target, link);
  EXPECT_THAT(what_of([&] { create_new_file(link); }),
              testing::HasSubstr("cannot create '" + link.string() + "'"));
  EXPECT_FALSE(fs::exists(target));
  EXPECT_TRUE(fs::is_symlink(link));
}

TEST(OutputFile, IsWrittenAsItsPartialAndCommittedIntoPlace) {
  TempDir dir;
  const fs::path path = dir / "run.csv";
  OutputFile out(path);
  EXPECT_EQ(out.partial(), dir / "run.csv.partial");
  out.write("t,a\n");
  out.write("0,1\n");
  EXPECT_TRUE(fs::exists(out.partial()));
  EXPECT_FALSE(fs::exists(path));
  EXPECT_EQ(read_file(out.partial()), "");  // buffered
  EXPECT_EQ(out.commit(), path);
  EXPECT_EQ(read_file(path), "t,a\n0,1\n");
  EXPECT_FALSE(fs::exists(dir / "run.csv.partial"));
}

TEST(OutputFile, ThatIsNotCommittedStaysPartialWithWhatWasWritten) {
  TempDir dir;
  const fs::path path = dir / "run.csv";
  write_file(path, "an earlier run's\n");
  {
    OutputFile out(path);
    out.write("t,a\n0,1\n");
  }  // a run that did not complete
  EXPECT_EQ(read_file(dir / "run.csv.partial"), "t,a\n0,1\n");
  EXPECT_EQ(read_file(path), "an earlier run's\n");  // replaced only by a commit
  {
    OutputFile out(path);
    out.write("t,b\n");
    out.keep_partial();
  }
  EXPECT_EQ(read_file(dir / "run.csv.partial"), "t,b\n");
  {
    OutputFile out(path);
    out.discard();
  }
  EXPECT_FALSE(fs::exists(dir / "run.csv.partial"));
  EXPECT_TRUE(fs::exists(path));
}

TEST(OutputFile, RemovesAnEarlierCompleteFileWhenAsked) {
  TempDir dir;
  const fs::path path = dir / "run.csv";
  write_file(path, "an earlier run's\n");
  OutputFile out(path, {.remove_earlier = true});
  EXPECT_FALSE(fs::exists(path));  // while it is written, only its .partial is there
  out.write("new\n");
  out.commit();
  EXPECT_EQ(read_file(path), "new\n");
}

TEST(OutputFile, ReplacesALinkAtItsPartialWithoutFollowingIt) {
  TempDir dir;
  const fs::path victim = dir / "victim", path = dir / "run.csv";
  write_file(victim, "keep me\n");
  fs::create_symlink(victim, dir / "run.csv.partial");
  OutputFile out(path);
  out.write("rows\n");
  out.commit();
  EXPECT_EQ(read_file(victim), "keep me\n");
  EXPECT_EQ(read_file(path), "rows\n");
  EXPECT_FALSE(fs::is_symlink(path));
}

TEST(OutputFile, CanHaveAPartialOfAnotherName) {
  TempDir dir;
  OutputFile out(dir / "runs.csv", {.partial = dir / "runs.csv.sorted.partial"});
  out.write("run\n");
  EXPECT_TRUE(fs::exists(dir / "runs.csv.sorted.partial"));
  out.commit();
  EXPECT_EQ(read_file(dir / "runs.csv"), "run\n");
}

TEST(OutputFile, WritesPastItsBufferInOrder) {
  TempDir dir;
  OutputFile out(dir / "big", {.buffer_bytes = 8});
  std::string expected;
  for (int i = 0; i < 100; ++i) {
    const std::string piece(static_cast<std::size_t>(i % 13), static_cast<char>('a' + i % 26));
    out.write(piece);
    expected += piece;
  }
  const OutputFile::Written w = out.write_now("end");
  EXPECT_EQ(w.error, 0);
  EXPECT_EQ(w.bytes, 3u);
  out.commit();
  EXPECT_EQ(read_file(dir / "big"), expected + "end");
}

TEST(OutputFile, AFailedWriteNamesThePartialAndTheReason) {
  TempDir dir;
  if (!fs::exists("/dev/full")) GTEST_SKIP() << "no /dev/full";
  OutputFile out(dir / "f", {.buffer_bytes = 0});
  // The descriptor is made to write to /dev/full, where every write fails with ENOSPC.
  const FileDescriptor full(::open("/dev/full", O_WRONLY | O_CLOEXEC));
  ASSERT_TRUE(full);
  ASSERT_EQ(::dup2(full.get(), out.fd()), out.fd());
  EXPECT_EQ(what_of([&] { out.write("x"); }),
            "cannot write '" + (dir / "f.partial").string() + "': No space left on device");
}

TEST(OutputFile, CannotBeMadeInAFolderThatIsNotThere) {
  TempDir dir;
  EXPECT_EQ(what_of([&] { OutputFile out(dir / "no/such/f.png"); }),
            "cannot create '" + (dir / "no/such/f.png.partial").string() +
                "': No such file or directory");
}

// ---- CSV -----------------------------------------------------------------------------------

std::vector<std::string> split(std::string record) {
  std::vector<std::string_view> fields;
  const std::string_view wrong = csv::split_fields(record, fields);
  EXPECT_EQ(wrong, "") << record;
  return {fields.begin(), fields.end()};
}

TEST(Csv, TextFieldsRoundTrip) {
  const std::vector<std::string> texts = {"plain",       "a,b",  "say \"hi\"", "two\nlines",
                                          "cr\r\nlf",    "",     " padded ",   "\ttab",
                                          "#not a note", "\"\"", ",",          "x\""};
  std::vector<std::string> fields;
  for (const std::string& t : texts)
    fields.push_back(csv::field(t));
  std::string record = csv::line(fields);
  EXPECT_TRUE(csv::record_complete(record));
  record.pop_back();  // the line break
  EXPECT_EQ(split(record), texts);
  // Only what needs quotes is quoted.
  EXPECT_EQ(csv::field("diff.stage2[1]"), "diff.stage2[1]");
  EXPECT_EQ(csv::field("a,b"), "\"a,b\"");
  EXPECT_EQ(csv::field("say \"hi\""), "\"say \"\"hi\"\"\"");
}

TEST(Csv, ARecordGoesOnPastALineBreakInsideQuotes) {
  EXPECT_FALSE(csv::record_complete("1,\"two"));
  EXPECT_TRUE(csv::record_complete("1,\"two\nlines\""));
  EXPECT_TRUE(csv::record_complete("1,a\"b"));        // a quote inside a field is text
  EXPECT_FALSE(csv::record_complete("1, \"a\"\"b"));  // "" is a quote in a quoted field
  EXPECT_EQ(split("1, \"two\nlines\" ,3\r"), (std::vector<std::string>{"1", "two\nlines", "3"}));
}

TEST(Csv, FieldsAreTrimmedAsCsvSourceAlwaysTrimmedThem) {
  EXPECT_EQ(split(" 0 ,\t+1\t,2e-3\r"), (std::vector<std::string>{"0", "+1", "2e-3"}));
  EXPECT_EQ(split(""), (std::vector<std::string>{""}));
  EXPECT_EQ(split("a,,"), (std::vector<std::string>{"a", "", ""}));
}

TEST(Csv, BadQuotingIsSaid) {
  std::vector<std::string_view> fields;
  std::string open = "1,\"two";
  EXPECT_EQ(csv::split_fields(open, fields), "a quoted field is not closed");
  std::string after = "1,\"two\"x,3";
  EXPECT_EQ(csv::split_fields(after, fields), "a quoted field has more after its closing quote");
}

TEST(Csv, NumbersAreTheShortestThatReadBack) {
  EXPECT_EQ(csv::number(1.25e-3), "1.25E-3");
  EXPECT_EQ(csv::number(-3.5), "-3.5E0");
  EXPECT_EQ(csv::number(0.0), "0E0");
  EXPECT_EQ(csv::number(std::numeric_limits<double>::quiet_NaN()), "");
  EXPECT_EQ(csv::number(-std::numeric_limits<double>::infinity()), "-inf");
  char buf[csv::kNumberChars];
  const double longest = -2.2250738585072014E-308;
  EXPECT_EQ(std::string(buf, csv::write_number(longest, buf)), "-2.2250738585072014E-308");
  for (const double v : {0.1, 1.0 / 3, 6.02214076e23, 5e-324, 1.7976931348623157e308}) {
    double back = 0;
    EXPECT_TRUE(csv::parse_number(csv::number(v), back));
    EXPECT_EQ(back, v);
  }
  EXPECT_EQ(csv::value_field(json(3)), "3");
  EXPECT_EQ(csv::value_field(json(0.5)), "5E-1");
  EXPECT_EQ(csv::value_field(json("a,b")), "\"a,b\"");
  EXPECT_EQ(csv::value_field(json::array({1, 2})), "\"[1,2]\"");
}

TEST(Csv, ReadersNameTheFileAndLineOfBadQuoting) {
  TempDir dir;
  write_file(dir / "in.csv", "t,\"v\nalue\"\n0,1\n1,\"2\n");
  const json doc =
      graph(sim(1, 0.1),
            {{"src", {{"type", "csv_source"}, {"params", {{"path", (dir / "in.csv").string()}}}}},
             {"sink", memory_sink({"u"})}},
            json::array({{{"from", "src.y"}, {"to", "sink.u"}}}));
  BuildOptions o;
  o.allow_outside_paths = true;
  const GraphError e = error_of(doc, builtins(), o);
  EXPECT_THAT(e.what(),
              testing::HasSubstr((dir / "in.csv").string() + ":4: a quoted field is not closed"));
}

}  // namespace
