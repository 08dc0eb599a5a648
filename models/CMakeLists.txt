omniloc_module(omniloc_models models DEPS omniloc_layers)
