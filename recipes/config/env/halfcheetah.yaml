name: halfcheetah
