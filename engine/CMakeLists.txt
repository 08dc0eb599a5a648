omniloc_module(omniloc_engine engine DEPS OpenMP::OpenMP_CXX nlohmann_json::nlohmann_json)
