from loss_slam_cli.cli import main

main()
