#include "server/perception/assets.h"

#include <cstdlib>
#include <fstream>

namespace tether::perception {
namespace {

std::string FromEnv(const char* name, const char* fallback) {
  const char* value = std::getenv(name);
  return value != nullptr && value[0] != '\0' ? value : fallback;
}

}  // namespace

std::string AssetsDir() { return FromEnv("TETHER_ASSETS_DIR", TETHER_DEFAULT_ASSETS_DIR); }
std::string ModelsDir() { return FromEnv("TETHER_MODELS_DIR", TETHER_DEFAULT_MODELS_DIR); }
std::string AssetImage(const std::string& name) { return AssetsDir() + "/images/" + name; }
std::string AssetModel(const std::string& name) { return AssetsDir() + "/models/" + name; }
std::string FetchedModel(const std::string& name) { return ModelsDir() + "/" + name; }

bool FileExists(const std::string& path) { return std::ifstream(path, std::ios::binary).good(); }

}  // namespace tether::perception
