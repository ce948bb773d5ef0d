from kbt.cli import main

main()
