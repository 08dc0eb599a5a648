omniloc_module(omniloc_layers layers DEPS omniloc_engine)
