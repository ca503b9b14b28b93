from hopstudy.cli import main

main()
