from .cli import console

if __name__ == "__main__":  # not when a worker process imports it (multiprocessing spawn)
    console()
