#pragma once
// Where the development assets are: the shared test assets (photos and the
// models that are not on npm) and the models scripts/fetch-models fetched.
// For tests and the benchmark only; a deployment names its models in the
// configuration (perception.models_dir and the paths).

#include <string>

namespace tether::perception {

// $TETHER_ASSETS_DIR, else the build's TETHER_DEFAULT_ASSETS_DIR
// (../shared/assets from the repository root).
std::string AssetsDir();
// $TETHER_MODELS_DIR, else the build's TETHER_DEFAULT_MODELS_DIR (models/ at
// the repository root).
std::string ModelsDir();
// AssetsDir()/images/NAME and AssetsDir()/models/NAME.
std::string AssetImage(const std::string& name);
std::string AssetModel(const std::string& name);
// ModelsDir()/NAME.
std::string FetchedModel(const std::string& name);

bool FileExists(const std::string& path);

}  // namespace tether::perception
