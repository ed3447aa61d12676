from trajprep.cli import main

main()
