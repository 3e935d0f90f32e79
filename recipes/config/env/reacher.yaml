name: reacher
