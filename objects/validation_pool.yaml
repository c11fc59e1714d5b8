# validation pool as an object set: pybullet_data/random_urdfs rescaled to a largest side of
# 3-8 cm with random mass, friction and colour, drawn as twin.datagen draws them for a scene
# (one draw per object, seed 0).
# Written by: python -m twin.datagen.objects --pool validation --out objects/validation_pool.yaml --seed 0
name: validation_pool
objects:
- name: ru800
  urdf: pybullet_data/random_urdfs/800/800.urdf
  scale: 0.364026
  mass: 0.1406
  friction: 0.54
  color: [0.638, 0.116, 0.538, 1.0]
- name: ru801
  urdf: pybullet_data/random_urdfs/801/801.urdf
  scale: 0.58899
  mass: 0.0448
  friction: 0.761
  color: [0.042, 0.871, 0.232, 1.0]
- name: ru802
  urdf: pybullet_data/random_urdfs/802/802.urdf
  scale: 0.277317
  mass: 0.1146
  friction: 0.567
  color: [0.465, 0.355, 0.522, 1.0]
- name: ru803
  urdf: pybullet_data/random_urdfs/803/803.urdf
  scale: 0.540327
  mass: 0.0701
  friction: 0.791
  color: [0.37, 0.439, 0.281, 1.0]
- name: ru804
  urdf: pybullet_data/random_urdfs/804/804.urdf
  scale: 0.75675
  mass: 0.1205
  friction: 0.959
  color: [0.168, 0.761, 0.259, 1.0]
- name: ru805
  urdf: pybullet_data/random_urdfs/805/805.urdf
  scale: 0.659567
  mass: 0.1018
  friction: 0.753
  color: [0.317, 0.585, 0.563, 1.0]
- name: ru806
  urdf: pybullet_data/random_urdfs/806/806.urdf
  scale: 0.505853
  mass: 0.0943
  friction: 0.742
  color: [0.234, 0.643, 0.445, 1.0]
- name: ru807
  urdf: pybullet_data/random_urdfs/807/807.urdf
  scale: 0.37488
  mass: 0.0417
  friction: 0.779
  color: [0.255, 0.447, 0.521, 1.0]
- name: ru808
  urdf: pybullet_data/random_urdfs/808/808.urdf
  scale: 0.404259
  mass: 0.0988
  friction: 0.935
  color: [0.434, 0.203, 0.434, 1.0]
- name: ru809
  urdf: pybullet_data/random_urdfs/809/809.urdf
  scale: 0.285118
  mass: 0.0997
  friction: 0.757
  color: [0.209, 0.141, 0.697, 1.0]
- name: ru810
  urdf: pybullet_data/random_urdfs/810/810.urdf
  scale: 0.303138
  mass: 0.0529
  friction: 0.924
  color: [0.642, 0.427, 0.099, 1.0]
- name: ru811
  urdf: pybullet_data/random_urdfs/811/811.urdf
  scale: 0.239696
  mass: 0.1401
  friction: 0.898
  color: [0.201, 0.8, 0.718, 1.0]
- name: ru812
  urdf: pybullet_data/random_urdfs/812/812.urdf
  scale: 0.251521
  mass: 0.0251
  friction: 0.673
  color: [0.248, 0.199, 0.644, 1.0]
- name: ru813
  urdf: pybullet_data/random_urdfs/813/813.urdf
  scale: 0.496573
  mass: 0.0246
  friction: 0.768
  color: [0.933, 0.502, 0.966, 1.0]
- name: ru814
  urdf: pybullet_data/random_urdfs/814/814.urdf
  scale: 0.340233
  mass: 0.0838
  friction: 0.942
  color: [0.863, 0.859, 0.103, 1.0]
- name: ru815
  urdf: pybullet_data/random_urdfs/815/815.urdf
  scale: 0.372129
  mass: 0.0233
  friction: 0.816
  color: [0.216, 0.178, 0.292, 1.0]
- name: ru816
  urdf: pybullet_data/random_urdfs/816/816.urdf
  scale: 0.32847
  mass: 0.0575
  friction: 0.659
  color: [0.959, 0.373, 0.171, 1.0]
- name: ru817
  urdf: pybullet_data/random_urdfs/817/817.urdf
  scale: 0.787353
  mass: 0.0699
  friction: 0.904
  color: [0.252, 0.51, 0.315, 1.0]
- name: ru818
  urdf: pybullet_data/random_urdfs/818/818.urdf
  scale: 0.35737
  mass: 0.1269
  friction: 0.601
  color: [0.741, 0.432, 0.719, 1.0]
- name: ru819
  urdf: pybullet_data/random_urdfs/819/819.urdf
  scale: 0.551101
  mass: 0.0904
  friction: 0.856
  color: [0.846, 0.086, 0.086, 1.0]
- name: ru820
  urdf: pybullet_data/random_urdfs/820/820.urdf
  scale: 0.241142
  mass: 0.0608
  friction: 0.717
  color: [0.332, 0.435, 0.168, 1.0]
- name: ru821
  urdf: pybullet_data/random_urdfs/821/821.urdf
  scale: 0.748749
  mass: 0.0335
  friction: 0.957
  color: [0.625, 0.047, 0.783, 1.0]
- name: ru822
  urdf: pybullet_data/random_urdfs/822/822.urdf
  scale: 0.4283
  mass: 0.103
  friction: 0.73
  color: [0.088, 0.17, 0.251, 1.0]
- name: ru823
  urdf: pybullet_data/random_urdfs/823/823.urdf
  scale: 0.480706
  mass: 0.1107
  friction: 0.94
  color: [0.75, 0.77, 0.504, 1.0]
- name: ru824
  urdf: pybullet_data/random_urdfs/824/824.urdf
  scale: 2.549485
  mass: 0.1445
  friction: 0.68
  color: [0.879, 0.105, 0.726, 1.0]
- name: ru825
  urdf: pybullet_data/random_urdfs/825/825.urdf
  scale: 0.343752
  mass: 0.1171
  friction: 0.911
  color: [0.483, 0.909, 0.602, 1.0]
- name: ru826
  urdf: pybullet_data/random_urdfs/826/826.urdf
  scale: 0.507809
  mass: 0.0409
  friction: 0.82
  color: [0.486, 0.351, 0.339, 1.0]
- name: ru827
  urdf: pybullet_data/random_urdfs/827/827.urdf
  scale: 0.640967
  mass: 0.0765
  friction: 0.714
  color: [0.359, 0.372, 0.803, 1.0]
- name: ru828
  urdf: pybullet_data/random_urdfs/828/828.urdf
  scale: 0.535283
  mass: 0.0787
  friction: 0.613
  color: [0.123, 0.329, 0.066, 1.0]
- name: ru829
  urdf: pybullet_data/random_urdfs/829/829.urdf
  scale: 0.438003
  mass: 0.1225
  friction: 0.53
  color: [0.734, 0.409, 0.022, 1.0]
- name: ru830
  urdf: pybullet_data/random_urdfs/830/830.urdf
  scale: 0.497459
  mass: 0.1439
  friction: 0.98
  color: [0.721, 0.503, 0.022, 1.0]
- name: ru831
  urdf: pybullet_data/random_urdfs/831/831.urdf
  scale: 0.335404
  mass: 0.0441
  friction: 0.664
  color: [0.782, 0.403, 0.565, 1.0]
- name: ru832
  urdf: pybullet_data/random_urdfs/832/832.urdf
  scale: 0.605344
  mass: 0.096
  friction: 0.806
  color: [0.319, 0.757, 0.462, 1.0]
- name: ru833
  urdf: pybullet_data/random_urdfs/833/833.urdf
  scale: 0.464213
  mass: 0.1378
  friction: 0.923
  color: [0.659, 0.379, 0.675, 1.0]
- name: ru834
  urdf: pybullet_data/random_urdfs/834/834.urdf
  scale: 0.270475
  mass: 0.0295
  friction: 0.915
  color: [0.266, 0.035, 0.149, 1.0]
- name: ru835
  urdf: pybullet_data/random_urdfs/835/835.urdf
  scale: 0.320273
  mass: 0.0851
  friction: 0.734
  color: [0.087, 0.294, 0.116, 1.0]
- name: ru836
  urdf: pybullet_data/random_urdfs/836/836.urdf
  scale: 0.513076
  mass: 0.0896
  friction: 0.943
  color: [0.096, 0.217, 0.401, 1.0]
- name: ru837
  urdf: pybullet_data/random_urdfs/837/837.urdf
  scale: 0.4767
  mass: 0.0867
  friction: 0.741
  color: [0.288, 0.582, 0.539, 1.0]
- name: ru838
  urdf: pybullet_data/random_urdfs/838/838.urdf
  scale: 0.755142
  mass: 0.1102
  friction: 0.588
  color: [0.525, 0.155, 0.516, 1.0]
- name: ru839
  urdf: pybullet_data/random_urdfs/839/839.urdf
  scale: 0.241227
  mass: 0.0937
  friction: 0.531
  color: [0.419, 0.702, 0.517, 1.0]
- name: ru840
  urdf: pybullet_data/random_urdfs/840/840.urdf
  scale: 0.645926
  mass: 0.1386
  friction: 0.736
  color: [0.354, 0.317, 0.545, 1.0]
- name: ru841
  urdf: pybullet_data/random_urdfs/841/841.urdf
  scale: 0.258781
  mass: 0.0593
  friction: 0.95
  color: [0.461, 0.539, 0.981, 1.0]
- name: ru842
  urdf: pybullet_data/random_urdfs/842/842.urdf
  scale: 0.742089
  mass: 0.1465
  friction: 0.723
  color: [0.796, 0.773, 0.191, 1.0]
- name: ru843
  urdf: pybullet_data/random_urdfs/843/843.urdf
  scale: 0.625204
  mass: 0.0765
  friction: 0.893
  color: [0.583, 0.459, 0.305, 1.0]
- name: ru844
  urdf: pybullet_data/random_urdfs/844/844.urdf
  scale: 0.282042
  mass: 0.0239
  friction: 0.52
  color: [0.039, 0.681, 0.341, 1.0]
- name: ru845
  urdf: pybullet_data/random_urdfs/845/845.urdf
  scale: 0.531252
  mass: 0.1333
  friction: 0.62
  color: [0.591, 0.036, 0.229, 1.0]
- name: ru846
  urdf: pybullet_data/random_urdfs/846/846.urdf
  scale: 0.254015
  mass: 0.0565
  friction: 0.508
  color: [0.019, 0.744, 0.755, 1.0]
- name: ru847
  urdf: pybullet_data/random_urdfs/847/847.urdf
  scale: 0.435163
  mass: 0.0801
  friction: 0.985
  color: [0.841, 0.485, 0.583, 1.0]
- name: ru848
  urdf: pybullet_data/random_urdfs/848/848.urdf
  scale: 0.495007
  mass: 0.0487
  friction: 0.976
  color: [0.672, 0.625, 0.33, 1.0]
- name: ru849
  urdf: pybullet_data/random_urdfs/849/849.urdf
  scale: 0.363654
  mass: 0.0256
  friction: 0.841
  color: [0.475, 0.698, 0.927, 1.0]
- name: ru850
  urdf: pybullet_data/random_urdfs/850/850.urdf
  scale: 0.36856
  mass: 0.0736
  friction: 0.765
  color: [0.643, 0.586, 0.324, 1.0]
- name: ru851
  urdf: pybullet_data/random_urdfs/851/851.urdf
  scale: 0.394903
  mass: 0.0393
  friction: 0.518
  color: [0.171, 0.177, 0.271, 1.0]
- name: ru852
  urdf: pybullet_data/random_urdfs/852/852.urdf
  scale: 0.348435
  mass: 0.0988
  friction: 0.538
  color: [0.336, 0.53, 0.96, 1.0]
- name: ru853
  urdf: pybullet_data/random_urdfs/853/853.urdf
  scale: 0.343308
  mass: 0.0725
  friction: 0.586
  color: [0.023, 0.745, 0.637, 1.0]
- name: ru854
  urdf: pybullet_data/random_urdfs/854/854.urdf
  scale: 0.299069
  mass: 0.0342
  friction: 0.625
  color: [0.221, 0.135, 0.801, 1.0]
- name: ru855
  urdf: pybullet_data/random_urdfs/855/855.urdf
  scale: 0.263808
  mass: 0.063
  friction: 0.68
  color: [0.294, 0.056, 0.276, 1.0]
- name: ru856
  urdf: pybullet_data/random_urdfs/856/856.urdf
  scale: 0.359389
  mass: 0.0544
  friction: 0.685
  color: [0.536, 0.534, 0.906, 1.0]
- name: ru857
  urdf: pybullet_data/random_urdfs/857/857.urdf
  scale: 0.455107
  mass: 0.0372
  friction: 0.682
  color: [0.405, 0.328, 0.087, 1.0]
- name: ru858
  urdf: pybullet_data/random_urdfs/858/858.urdf
  scale: 0.452583
  mass: 0.029
  friction: 0.645
  color: [0.379, 0.135, 0.025, 1.0]
- name: ru859
  urdf: pybullet_data/random_urdfs/859/859.urdf
  scale: 0.618616
  mass: 0.0773
  friction: 0.781
  color: [0.462, 0.425, 0.663, 1.0]
- name: ru860
  urdf: pybullet_data/random_urdfs/860/860.urdf
  scale: 0.301908
  mass: 0.1163
  friction: 0.866
  color: [0.16, 0.328, 0.345, 1.0]
- name: ru861
  urdf: pybullet_data/random_urdfs/861/861.urdf
  scale: 0.446761
  mass: 0.0789
  friction: 0.75
  color: [0.65, 0.02, 0.679, 1.0]
- name: ru862
  urdf: pybullet_data/random_urdfs/862/862.urdf
  scale: 0.283847
  mass: 0.1356
  friction: 0.905
  color: [0.522, 0.24, 0.344, 1.0]
- name: ru863
  urdf: pybullet_data/random_urdfs/863/863.urdf
  scale: 0.678031
  mass: 0.1153
  friction: 0.796
  color: [0.383, 0.409, 0.221, 1.0]
- name: ru864
  urdf: pybullet_data/random_urdfs/864/864.urdf
  scale: 0.684867
  mass: 0.0243
  friction: 0.758
  color: [0.297, 0.071, 0.616, 1.0]
- name: ru865
  urdf: pybullet_data/random_urdfs/865/865.urdf
  scale: 0.281983
  mass: 0.1271
  friction: 0.573
  color: [0.504, 0.721, 0.391, 1.0]
- name: ru866
  urdf: pybullet_data/random_urdfs/866/866.urdf
  scale: 0.396485
  mass: 0.0556
  friction: 0.755
  color: [0.508, 0.131, 0.118, 1.0]
- name: ru867
  urdf: pybullet_data/random_urdfs/867/867.urdf
  scale: 0.404026
  mass: 0.1267
  friction: 0.924
  color: [0.681, 0.316, 0.558, 1.0]
- name: ru868
  urdf: pybullet_data/random_urdfs/868/868.urdf
  scale: 0.389423
  mass: 0.0968
  friction: 0.709
  color: [0.489, 0.297, 0.431, 1.0]
- name: ru869
  urdf: pybullet_data/random_urdfs/869/869.urdf
  scale: 0.69384
  mass: 0.0284
  friction: 0.69
  color: [0.879, 0.967, 0.167, 1.0]
- name: ru870
  urdf: pybullet_data/random_urdfs/870/870.urdf
  scale: 0.609785
  mass: 0.1041
  friction: 0.692
  color: [0.232, 0.147, 0.261, 1.0]
- name: ru871
  urdf: pybullet_data/random_urdfs/871/871.urdf
  scale: 0.415288
  mass: 0.148
  friction: 0.786
  color: [0.408, 0.858, 0.496, 1.0]
- name: ru872
  urdf: pybullet_data/random_urdfs/872/872.urdf
  scale: 0.328588
  mass: 0.0224
  friction: 0.933
  color: [0.996, 0.538, 0.288, 1.0]
- name: ru873
  urdf: pybullet_data/random_urdfs/873/873.urdf
  scale: 0.461047
  mass: 0.0348
  friction: 0.952
  color: [0.354, 0.191, 0.608, 1.0]
- name: ru874
  urdf: pybullet_data/random_urdfs/874/874.urdf
  scale: 0.382468
  mass: 0.0814
  friction: 0.798
  color: [0.768, 0.57, 0.071, 1.0]
- name: ru875
  urdf: pybullet_data/random_urdfs/875/875.urdf
  scale: 0.663304
  mass: 0.0266
  friction: 0.762
  color: [0.205, 0.299, 0.551, 1.0]
- name: ru876
  urdf: pybullet_data/random_urdfs/876/876.urdf
  scale: 0.560715
  mass: 0.1269
  friction: 0.741
  color: [0.387, 0.649, 0.479, 1.0]
- name: ru877
  urdf: pybullet_data/random_urdfs/877/877.urdf
  scale: 0.807848
  mass: 0.0428
  friction: 0.807
  color: [0.495, 0.73, 0.785, 1.0]
- name: ru878
  urdf: pybullet_data/random_urdfs/878/878.urdf
  scale: 0.760022
  mass: 0.1343
  friction: 0.569
  color: [0.259, 0.53, 0.338, 1.0]
- name: ru879
  urdf: pybullet_data/random_urdfs/879/879.urdf
  scale: 0.519786
  mass: 0.1266
  friction: 0.932
  color: [0.784, 0.402, 0.154, 1.0]
- name: ru880
  urdf: pybullet_data/random_urdfs/880/880.urdf
  scale: 0.565097
  mass: 0.0735
  friction: 0.819
  color: [0.07, 0.218, 0.862, 1.0]
- name: ru881
  urdf: pybullet_data/random_urdfs/881/881.urdf
  scale: 0.496986
  mass: 0.1043
  friction: 0.734
  color: [0.347, 0.269, 0.424, 1.0]
- name: ru882
  urdf: pybullet_data/random_urdfs/882/882.urdf
  scale: 0.713395
  mass: 0.0906
  friction: 0.901
  color: [0.517, 0.58, 0.156, 1.0]
- name: ru883
  urdf: pybullet_data/random_urdfs/883/883.urdf
  scale: 0.304923
  mass: 0.0901
  friction: 0.916
  color: [0.568, 0.895, 0.945, 1.0]
- name: ru884
  urdf: pybullet_data/random_urdfs/884/884.urdf
  scale: 0.253012
  mass: 0.0998
  friction: 0.518
  color: [0.291, 0.147, 0.337, 1.0]
- name: ru885
  urdf: pybullet_data/random_urdfs/885/885.urdf
  scale: 0.499846
  mass: 0.0538
  friction: 0.695
  color: [0.391, 0.632, 0.901, 1.0]
- name: ru886
  urdf: pybullet_data/random_urdfs/886/886.urdf
  scale: 0.709679
  mass: 0.0756
  friction: 0.718
  color: [0.591, 0.322, 0.269, 1.0]
- name: ru887
  urdf: pybullet_data/random_urdfs/887/887.urdf
  scale: 0.201156
  mass: 0.0825
  friction: 0.768
  color: [0.061, 0.037, 0.515, 1.0]
- name: ru888
  urdf: pybullet_data/random_urdfs/888/888.urdf
  scale: 0.25557
  mass: 0.1021
  friction: 0.703
  color: [0.992, 0.799, 0.29, 1.0]
- name: ru889
  urdf: pybullet_data/random_urdfs/889/889.urdf
  scale: 0.449153
  mass: 0.0285
  friction: 0.665
  color: [0.864, 0.478, 0.645, 1.0]
- name: ru890
  urdf: pybullet_data/random_urdfs/890/890.urdf
  scale: 0.548073
  mass: 0.0288
  friction: 0.696
  color: [0.473, 0.713, 0.717, 1.0]
- name: ru891
  urdf: pybullet_data/random_urdfs/891/891.urdf
  scale: 0.564107
  mass: 0.0898
  friction: 0.637
  color: [0.023, 0.465, 0.821, 1.0]
- name: ru892
  urdf: pybullet_data/random_urdfs/892/892.urdf
  scale: 0.267607
  mass: 0.0741
  friction: 0.771
  color: [0.134, 0.272, 0.437, 1.0]
- name: ru893
  urdf: pybullet_data/random_urdfs/893/893.urdf
  scale: 0.509312
  mass: 0.1114
  friction: 0.987
  color: [0.152, 0.136, 0.264, 1.0]
- name: ru894
  urdf: pybullet_data/random_urdfs/894/894.urdf
  scale: 0.729873
  mass: 0.1076
  friction: 0.688
  color: [0.589, 0.076, 0.589, 1.0]
- name: ru895
  urdf: pybullet_data/random_urdfs/895/895.urdf
  scale: 0.649064
  mass: 0.0685
  friction: 0.514
  color: [0.308, 0.033, 0.133, 1.0]
- name: ru896
  urdf: pybullet_data/random_urdfs/896/896.urdf
  scale: 0.372407
  mass: 0.0654
  friction: 0.921
  color: [0.339, 0.937, 0.164, 1.0]
- name: ru897
  urdf: pybullet_data/random_urdfs/897/897.urdf
  scale: 0.32399
  mass: 0.0251
  friction: 0.65
  color: [0.126, 0.209, 0.419, 1.0]
- name: ru898
  urdf: pybullet_data/random_urdfs/898/898.urdf
  scale: 0.419687
  mass: 0.0464
  friction: 0.69
  color: [0.287, 0.318, 0.069, 1.0]
- name: ru899
  urdf: pybullet_data/random_urdfs/899/899.urdf
  scale: 0.50124
  mass: 0.084
  friction: 0.774
  color: [0.273, 0.967, 0.311, 1.0]
