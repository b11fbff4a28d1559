# expect: expected a mapping with a 'targets' list
# nothing but a comment
