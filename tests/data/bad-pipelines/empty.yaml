# expect: - empty pipeline file
