name: mountaincar
