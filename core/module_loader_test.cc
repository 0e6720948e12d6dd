#include "core/module_loader.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "core/error.h"
#include "tests/temp_dir.h"

namespace chambercal {
namespace {

TEST(ModuleLoader, ListsEveryPlaceTriedWhenNoneHasTheModule) {
  ::unsetenv("CHAMBERCAL_TEST_MODULE");
  std::string error;
  EXPECT_EQ(OpenModule("libchambercal_no_such_module.so", "CHAMBERCAL_TEST_MODULE",
                       "/nonexistent/m.so", "entry", &error),
            nullptr);
  EXPECT_NE(error.find("/libchambercal_no_such_module.so: not found"), std::string::npos) << error;
  EXPECT_NE(error.find("/../lib/chambercal/libchambercal_no_such_module.so: not found"),
            std::string::npos)
      << error;
  EXPECT_NE(error.find("/nonexistent/m.so: not found"), std::string::npos) << error;
}

TEST(ModuleLoader, ReportsAFileThatIsNotASharedObject) {
  const testing::TempDir tmp;
  const std::filesystem::path bad = tmp.path() / "chambercal_not_a_module";
  std::ofstream(bad) << "not an ELF file\n";
  ::setenv("CHAMBERCAL_TEST_MODULE", bad.c_str(), 1);
  std::string error;
  EXPECT_EQ(
      OpenModule("libchambercal_no_such_module.so", "CHAMBERCAL_TEST_MODULE", "", "entry", &error),
      nullptr);
  EXPECT_NE(error.find(bad.string() + ": "), std::string::npos) << error;
  EXPECT_EQ(error.find(bad.string() + ": not found"), std::string::npos) << error;
  try {
    LoadModuleTable("libchambercal_no_such_module.so", "CHAMBERCAL_TEST_MODULE", "", "entry", 1);
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kIo);
    EXPECT_NE(std::string(e.what()).find("libchambercal_no_such_module.so"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("CHAMBERCAL_TEST_MODULE"), std::string::npos) << e.what();
  }
  ::unsetenv("CHAMBERCAL_TEST_MODULE");
}

}  // namespace
}  // namespace chambercal
